"""Language visuomotor policy: attention over detected objects, then motor-primitive weights and phase."""
