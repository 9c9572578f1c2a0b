# The paper's second experiment (section 6, eq. 25): tool on the circle
# x = 0.3 sin(1.5 t) + 0.4, y = 0.3 cos(1.5 t) + 0.4, z = 0.01 (0.45 m/s), one lap (4.2 s).
# Plant: drag, added masses and added inertias 20 % above the model's; at t = 2 s every drive's
# kv and Mfr rise 20 % above nominal. Schema: docs/scenarios.md.
name: paper_circle
duration: 4.2
control_period: 0.001
arm:
  urdf: config/paper_arm.urdf
  hydro: config/paper_arm_hydro.yaml
drives: config/paper_drives.yaml
path:
  type: circle
  center: [0.4, 0.4, 0.01]
  radius: 0.3
  rate: 1.5
plant:
  hydro_scale: {drag: 1.2, added_mass: 1.2, added_inertia: 1.2}
  payload: null
  current: [0.0, 0.0, 0.0]
events:
  - {time: 2.0, joints: all, scale: {kv: 1.2, Mfr: 1.2}}
sensors:                     # docs/sim.md "Sensors"; scale 0 = perfect (the paper's simulation),
  preset: nominal            # 1 = the nominal drive sensors, 3 = three times as bad
  scale: 0.0
  seed: 1
