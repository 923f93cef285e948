# Experiment 1, "Dexter's Table" (Hart 2009, Sec. IV-A.1): the green table alone.
name: table
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
behaviours: ["SEARCHTRACK(green)", "REACHTOUCH(green)"]
