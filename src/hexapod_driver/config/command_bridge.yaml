# command_bridge: deviations from its parameter table's defaults (every parameter, its default, range
# and description: docs/parameters.md). None: the defaults are the bench's.
command_bridge:
  ros__parameters: {}
