# Drifting (docs/rewards.md): the three-objects table plus a cyan ball whose nominal position
# drifts 3 mm per action along y (from y = -0.15 m to +0.15 m over 100 actions), about which it
# is relocated with a 1 cm spread: a non-stationary object. Its model's mean lags the ball and
# its variance keeps growing, so a curiosity that tracks change should keep engaging it
# (habituation late or never), while the stationary balls quiesce as in three-objects.
name: drifting
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.58, 0.0, 0.79], size: [0.04], relocation_variance: 0.05, relocation_units: m}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.25, relocation_units: m}
  - {name: drifting_ball, colour: cyan, shape: ball, position: [0.75, -0.15, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m, drift: [0.0, 0.003, 0.0]}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)", "REACHTOUCH(cyan)"]
