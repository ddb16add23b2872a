# Large slosh: the standard profile sized for twice the standard slosh or more (the paper's rig
# test went past 45 degrees of wave angle); what a controller must damp without riding the
# bridge's stroke envelope.
name: large
excitation:
  kind: sine
  cycles: 5
  taper_cycles: 1
  target_slosh_amplitude:        # m, per case
    600L: 0.12
    1100L: 0.15
free_motion: 10.0                # s
engage_mode: at_force_maximum
control: 10.0                    # s
