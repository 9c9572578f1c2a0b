# Hydrodynamics of the paper's 3-DOF arm (NOTES.md section 5). Link frames as in paper_arm.urdf.
# Added mass in the paper's form: scalar mass at the centre of buoyancy plus an added inertia
# tensor about it (link axes; "axial" is the link's own axis). Drag: quadratic strip theory with
# k* = 0.6, roll drag kL = 0.12. Neutral buoyancy: volume = m / rho. Format: docs/arm_format.md.
water:
  density: 1000.0
  current: [0.0, 0.0, 0.0]
effects: {added_mass: true, buoyancy: true, gravity: true, drag: true, roll_drag: true}
drag_integration: {method: closed_form, segments: 10}
tool: {frame: tool}
links:
  link1:
    cylinder: {radius: 0.05, length: 0.05, axis: [0.0, 0.0, 1.0], origin: [0.0, 0.0, 0.0]}
    buoyancy: {volume: neutral, center: [0.0, 0.0, 0.025]}
    added_mass: {form: paper, mass: 0.1, inertia: [1.5e-4, 1.5e-4, 1.0e-4]}
    drag: {law: quadratic, coefficient: 0.6, roll_coefficient: 0.12}
  link2:
    cylinder: {radius: 0.05, length: 0.5, axis: [1.0, 0.0, 0.0], origin: [0.0, 0.0, 0.0]}
    buoyancy: {volume: neutral, center: [0.25, 0.0, 0.0]}
    added_mass: {form: paper, mass: 1.075, inertia: [1.4e-3, 0.026, 0.026]}
    drag: {law: quadratic, coefficient: 0.6, roll_coefficient: 0.12}
  link3:
    cylinder: {radius: 0.05, length: 0.5, axis: [1.0, 0.0, 0.0], origin: [0.0, 0.0, 0.0]}
    buoyancy: {volume: neutral, center: [0.25, 0.0, 0.0]}
    added_mass: {form: paper, mass: 1.075, inertia: [1.4e-3, 0.026, 0.026]}
    drag: {law: quadratic, coefficient: 0.6, roll_coefficient: 0.12}
