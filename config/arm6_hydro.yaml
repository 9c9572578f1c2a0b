# Hydrodynamics of the umm 6-DOF arm (arm6.urdf). Added mass in the 6x6 diagonal (Fossen) form with the
# slender-cylinder defaults (rho pi r^2 l across the axis, 0 along it; rho pi r^2 l^3/12 for rotation across
# the axis), buoyancy of the full cylinder volume, quadratic cross-flow drag Cd = 1.0, roll drag kL = 0.1.
water:
  density: 1025.0
  current: [0.0, 0.0, 0.0]
effects: {added_mass: true, buoyancy: true, gravity: true, drag: true, roll_drag: true}
drag_integration: {method: closed_form, segments: 10}
tool: {frame: tool}
links:
  link1:
    cylinder: {radius: 0.045, length: 0.15, axis: [0.0, 0.0, 1.0]}
    buoyancy: {volume: cylinder}
    added_mass: {form: diagonal6}
    drag: {law: quadratic, coefficient: 1.0, roll_coefficient: 0.1}
  link2:
    cylinder: {radius: 0.04, length: 0.4, axis: [1.0, 0.0, 0.0]}
    buoyancy: {volume: cylinder}
    added_mass: {form: diagonal6}
    drag: {law: quadratic, coefficient: 1.0, roll_coefficient: 0.1}
  link3:
    cylinder: {radius: 0.035, length: 0.35, axis: [1.0, 0.0, 0.0]}
    buoyancy: {volume: cylinder}
    added_mass: {form: diagonal6}
    drag: {law: quadratic, coefficient: 1.0, roll_coefficient: 0.1}
  link4:
    cylinder: {radius: 0.03, length: 0.1, axis: [1.0, 0.0, 0.0]}
    buoyancy: {volume: cylinder}
    added_mass: {form: diagonal6}
    drag: {law: quadratic, coefficient: 1.0, roll_coefficient: 0.1}
  link5:
    cylinder: {radius: 0.03, length: 0.1, axis: [1.0, 0.0, 0.0]}
    buoyancy: {volume: cylinder}
    added_mass: {form: diagonal6}
    drag: {law: quadratic, coefficient: 1.0, roll_coefficient: 0.1}
  link6:
    cylinder: {radius: 0.025, length: 0.08, axis: [1.0, 0.0, 0.0]}
    buoyancy: {volume: cylinder}
    added_mass: {form: diagonal6}
    drag: {law: quadratic, coefficient: 1.0, roll_coefficient: 0.1}
