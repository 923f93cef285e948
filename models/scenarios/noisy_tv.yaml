# Noisy TV (docs/rewards.md): the three-objects table plus a magenta "TV" ball whose outcome is
# pure noise that no model can reduce: before every action it is put down anywhere on the table
# (uniform over +-0.23 m in x and +-0.48 m in y about [0.70, 0], the usable top beyond the
# front balls, for a 4 cm ball), in the sampled world and, through the scenario director, on the robot.
# A curiosity that follows a model's remaining error or its variance is drawn to it for ever;
# one that follows learning progress should leave it once its estimate stops improving.
name: noisy-tv
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.58, 0.0, 0.79], size: [0.04], relocation_variance: 0.05, relocation_units: m}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.25, relocation_units: m}
  - {name: tv_ball, colour: magenta, shape: ball, position: [0.70, 0.0, 0.79], size: [0.04], relocation_law: uniform, relocation_extent: [0.23, 0.48]}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)", "REACHTOUCH(magenta)"]
