# stroke_loop: deviations from its parameter table's defaults (every parameter, its default, range
# and description: docs/parameters.md). None: the defaults are the bench's.
stroke_loop:
  ros__parameters: {}
