# Parameters every node of the bench graph shares (the wildcard applies them to all nodes):
# control_rate_hz and case (defaults 200 Hz, 600L; docs/parameters.md). Set here, they change
# the whole graph; like every parameter file, this one holds only deviations from the defaults.
/**:
  ros__parameters: {}
