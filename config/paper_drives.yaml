# The paper's DC drives (NOTES.md sections 1 and 5), the same on every joint: nominal values,
# which the observers and compensators use; the simulator's plant applies the scenario's
# multipliers and faults on top. u_max / i_max are not in the paper: chosen so they do not bind
# on the paper's runs (docs/design.md), and reported by the simulator when they do.
defaults:
  J: 1.0e-4      # kg m^2, rotor + gearbox reduced to the rotor
  R: 0.2         # Ohm
  L: 0.002       # H
  kg: 35.0       # amplifier gain
  ip: 100.0      # gear ratio
  kw: 0.02       # V s/rad
  km: 0.02       # N m/A
  kv: 0.005      # N m s/rad, rotor side
  Mfr: 0.06      # N m, rotor side
  u_max: 10.0    # V at the amplifier input (350 V at the armature)
  i_max: 200.0   # A
  current_bandwidth: 3000.0   # rad/s (~480 Hz), the amplifier's current loop in current/effort mode; not in the paper
joints:
  joint1: {}
  joint2: {}
  joint3: {}
