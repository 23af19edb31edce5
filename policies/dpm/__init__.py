"""Deep predictive model (DPM) for active slip control: tactile windows -> the object's next angles."""
