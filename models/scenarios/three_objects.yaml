# Experiment 2, "Three Moving Objects" (Hart 2009, Sec. IV-A.2): after each action the
# balls are relocated with variances 0.01, 0.05 and 0.25 (the paper's "0.01m, 0.05m, 0.25m").
name: three-objects
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04], relocation_variance: 0.01}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.58, 0.0, 0.79], size: [0.04], relocation_variance: 0.05}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.25}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)"]
