# An acceleration request along the control axis (x of the hexapod's base frame, REP 103).
# The hexapod command bridge adds up the latest command of every source.
# header.stamp: sample time of the force measurement this command was computed from (the
#   rig's sample time travels with the data so the loop latency can be measured); for
#   sources not driven by the force stream (excitation), the time of computation.
std_msgs/Header header

uint8 SOURCE_CONTROLLER = 0
uint8 SOURCE_STROKE_LOOP = 1
uint8 SOURCE_EXCITATION = 2
uint8 source

float64 acceleration   # m/s^2, along +x

# true on a controller command computed without a new force sample (the controller's estimate
# watchdog: holding, then fading out over lost estimates). Its header.stamp is then the time of
# computation; the bridge uses the command from its next step and does not pass the stamp on as
# a sample time (no sample behind it: no loop latency to measure, no lockstep block answered).
bool no_new_sample
