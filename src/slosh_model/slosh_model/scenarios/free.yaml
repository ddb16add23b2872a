# No excitation: for runs where the rig simulator starts with an initial slosh amplitude.
name: free
excitation: {kind: none}
free_motion: 5.0
engage_mode: at_force_maximum
control: 10.0
