# The standard scenario of `./bench demo`: a sine near the slosh frequency builds up the slosh,
# the liquid moves freely, the controller engages at a force maximum and damps it.
name: standard
excitation:
  kind: sine                     # tapered sine x = X w(t) sin(w0 t) for whole cycles, envelope
  cycles: 5                      # w: raised-cosine ramps of taper_cycles at each end
  taper_cycles: 1
  target_slosh_amplitude: 0.066  # m; X builds it at the nominal w0 (the truth is
                                 # detuned from the nominal: ~0.059 m is reached, as the
                                 # untapered 0.063 m profile did)
free_motion: 10.0                # s
engage_mode: at_force_maximum    # or immediate
control: 10.0                    # s
