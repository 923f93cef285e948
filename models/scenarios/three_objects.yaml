# Experiment 2, "Three Moving Objects" (Hart 2009, Sec. IV-A.2): after each action the
# balls are relocated with variances 0.01, 0.05 and 0.25 (the paper's "0.01m, 0.05m, 0.25m").
# relocation_units: m reads them as the paper writes them, spreads in metres (a standard
# deviation per horizontal axis): 0.25 m^2 would be a 0.5 m standard deviation, throwing the
# blue ball off the 0.70 m deep table most of the time. The m^2 reading is an ablation in
# docs/interpretation.md.
name: three-objects
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.58, 0.0, 0.79], size: [0.04], relocation_variance: 0.05, relocation_units: m}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.25, relocation_units: m}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)"]
