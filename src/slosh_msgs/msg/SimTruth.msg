# Ground truth of the rig simulator, for evaluation only: never an input of the control loop.
std_msgs/Header header         # stamp: simulator sample time
string fluid_model             # linear, pendulum, two_mode, ...
float64 slosh_displacement     # m, first-mode slosh mass relative to the tank (Delta)
float64 slosh_velocity         # m/s, d/dt Delta
float64 slosh_amplitude        # m, energy-equivalent first-mode amplitude sqrt(2 E / k)
float64 slosh_amplitude_x_coupled  # m, the same of the modes with a horizontal force alone
                                  # (= slosh_amplitude unless the fluid has other modes)
float64 wave_angle             # rad, free-surface slope angle at the wall (first mode)
float64 energy                 # J, slosh energy (kinetic + potential) in the tank frame
float64 hexapod_position       # m, true platform position
float64 hexapod_velocity       # m/s
float64 hexapod_acceleration   # m/s^2
float64 force_x                # N, true x force between tank and platform (noise free)
uint32 setpoints_received      # setpoint datagrams the simulated rig accepted
uint32 limit_violations        # received setpoints outside the bridge limits it was told
