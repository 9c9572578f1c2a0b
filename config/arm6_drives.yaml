# Drives of the umm 6-DOF arm: the paper's drive on the three positioning joints, a smaller one on the wrist.
defaults: {J: 1.0e-4, R: 0.2, L: 0.002, kg: 35.0, ip: 100.0, kw: 0.02, km: 0.02, kv: 0.005, Mfr: 0.06,
           u_max: 10.0, i_max: 200.0}
joints:
  joint1: {}
  joint2: {}
  joint3: {}
  joint4: &wrist {J: 3.0e-5, R: 0.5, L: 0.001, kw: 0.015, km: 0.015, kv: 0.002, Mfr: 0.02, i_max: 60.0}
  joint5: *wrist
  joint6: *wrist
