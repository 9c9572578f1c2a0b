# The paper's first experiment (section 6, eq. 24): tool along y = 0.5 sin(10 x) + 0.05, z = 0.01,
# at |v| = 0.6 m/s for 4 s, starting at x0 = 0.1 m (not given in the paper; NOTES.md section 5).
# Plant: drag, added masses and added inertias 20 % above the model's; at t = 2 s every drive's
# kv and Mfr rise 20 % above nominal. Schema: docs/scenarios.md.
name: paper_sine
duration: 4.0
control_period: 0.001
arm:
  urdf: config/paper_arm.urdf
  hydro: config/paper_arm_hydro.yaml
drives: config/paper_drives.yaml
path:
  type: sine
  speed: 0.6
  x0: 0.1
  amplitude: 0.5
  wavenumber: 10.0
  y_offset: 0.05
  z: 0.01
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
