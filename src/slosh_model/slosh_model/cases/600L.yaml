# 600 l of water in the bench's upright cylindrical tank on the hexapod.
# Only measurable facts here; slosh parameters follow from Dodge's formulas (plant_case.py).
name: 600L
description: 600 l water, upright cylinder R = 0.70 m
tank: {kind: cylinder, radius: 0.70, height: 1.20}     # m
liquid:
  volume: 0.6                # m^3
  density: 998.0                                       # kg/m^3, water at 20 C
  kinematic_viscosity: 1.0e-6                          # m^2/s
m_structure: 250.0     # kg, tank shell and top frame above the load cells, without water
modes: 3
rig:                   # nominal actuation chain of the hexapod and force measurement
  drive_bandwidth_hz: 10.0
  drive_delay_s: 0.015
  sensor_bandwidth_hz: 50.0
uncertainty:           # ranges the robust design covers
  k: 0.20              # relative half-range of the spring constant (lumps m_s, paper's Delta_1)
  m_r: 0.15            # relative half-range of the rigid mass (Delta_3)
  delay: [0.005, 0.040]  # s, drive delay range (Delta_5, Pade 2)
  actuator: 0.20       # complex multiplicative uncertainty at the actuator (Delta_2), high-frequency gain
  sensor: 0.10         # complex multiplicative uncertainty at the sensor (Delta_4)
truth_deviation:       # how the simulated rig differs from this nominal (relative, delay in s)
  k: -0.08             # the paper found Dodge's values ~10 % off
  m_r: 0.05
  zeta: 0.5
  drive_delay_s: 0.005
