# Many objects (docs/rewards.md, bench/bench_scaling.py): eight balls in two rows of four (the
# front row no wider than three-objects', where the resting arms do not hide it from the cameras),
# relocated with spreads from 1 to 8 cm, so the program's state has 4^8 = 65536 predicate
# states and the tabular program meets states it has never seen at almost every step. The
# colours are the eight segmentable ball classes of dexter_drake.colours. The scaling bench
# explores the first k balls (k = 2..8) of this list.
name: many-objects
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m}
  - {name: orange_ball, colour: orange, shape: ball, position: [0.50, 0.075, 0.79], size: [0.04], relocation_variance: 0.02, relocation_units: m}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.50, -0.075, 0.79], size: [0.04], relocation_variance: 0.03, relocation_units: m}
  - {name: lime_ball, colour: lime, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.04, relocation_units: m}
  - {name: cyan_ball, colour: cyan, shape: ball, position: [0.72, 0.30, 0.79], size: [0.04], relocation_variance: 0.05, relocation_units: m}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.72, 0.10, 0.79], size: [0.04], relocation_variance: 0.06, relocation_units: m}
  - {name: purple_ball, colour: purple, shape: ball, position: [0.72, -0.10, 0.79], size: [0.04], relocation_variance: 0.07, relocation_units: m}
  - {name: magenta_ball, colour: magenta, shape: ball, position: [0.72, -0.30, 0.79], size: [0.04], relocation_variance: 0.08, relocation_units: m}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(orange)", "REACHTOUCH(yellow)", "REACHTOUCH(lime)", "REACHTOUCH(cyan)", "REACHTOUCH(blue)", "REACHTOUCH(purple)", "REACHTOUCH(magenta)"]
