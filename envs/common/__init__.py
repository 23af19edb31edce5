"""What every robot suite shares: the dual-UR5e world (`world`), damped least-squares IK (`ik`),
fingertip tactile arrays (`tactile`) and the schema features they record the same way (`features`)."""
