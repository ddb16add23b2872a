# A smooth position step of the hexapod (a cosine ramp), then free motion and control.
name: step
excitation:
  kind: step
  distance: 0.03                 # m
  duration: 0.5                  # s, ramp time (about a third of the slosh period)
free_motion: 10.0
engage_mode: at_force_maximum
control: 10.0
