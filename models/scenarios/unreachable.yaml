# Unreachable (docs/rewards.md): the three-objects table plus an orange ball on the table's far
# edge, 1.06 m from either shoulder, beyond the arms' reach (reach_radius in the calibration), so
# REACHTOUCH on it fails (on the robot always; in the sampled world with the calibration's
# out-of-reach likelihood). Its model learns only from the rare successes, so it stays young:
# a count bonus or a reward that pays for trying keeps coming back; r_aff pays only rho.
name: unreachable
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.58, 0.0, 0.79], size: [0.04], relocation_variance: 0.05, relocation_units: m}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.25, relocation_units: m}
  - {name: far_ball, colour: orange, shape: ball, position: [0.93, 0.0, 0.79], size: [0.04]}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)", "REACHTOUCH(orange)"]
