# The 6-DOF arm (config/arm6.*) drawing a 10 cm square in a horizontal plane at 0.2 m/s peak
# speed, carrying a 1 kg payload at the tool that no other node knows, with a worn drive:
# Coulomb friction of joint2 x1.5 from t = 2 s. Shows that nothing is tied to three joints.
name: arm6_square
duration: 4.0
control_period: 0.001
arm:
  urdf: config/arm6.urdf
  hydro: config/arm6_hydro.yaml
drives: config/arm6_drives.yaml
path:
  type: waypoints
  speed: 0.2
  points:
    - [0.6807, 0.2106, -0.1944]
    - [0.7807, 0.2106, -0.1944]
    - [0.7807, 0.3106, -0.1944]
    - [0.6807, 0.3106, -0.1944]
    - [0.6807, 0.2106, -0.1944]
plant:
  hydro_scale: {drag: 1.2, added_mass: 1.2, added_inertia: 1.2}
  payload: {mass: 1.0, center: [0.0, 0.0, 0.0], volume: 0.0}
  current: [0.0, 0.0, 0.0]
  initial_q: [0.3, -0.4, 1.2, 0.0, 0.6, 0.0]
events:
  - {time: 2.0, joints: [joint2], scale: {Mfr: 1.5}}
sensors:
  seed: 1
  noise: {position: 0.0, velocity: 0.0, current: 0.0}
  encoder_counts: 0
