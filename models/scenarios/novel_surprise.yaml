# Experiment 3, "Novel & Surprising Objects" (Hart 2009, Sec. IV-A.3): a red ball with small
# positional variance; a blue ball appears after 25 actions; after 50 actions the red ball
# moves 25 cm from its original location. "Small positional variance": read like experiment 2's
# red ball, a 0.01 m spread (relocation_units: m).
name: novel-surprise
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - name: red_ball
    colour: red
    shape: ball
    position: [0.50, 0.22, 0.79]
    size: [0.04]
    relocation_variance: 0.01
    relocation_units: m
    displacements: [{after: 50, offset: [0.0, -0.25, 0.0]}]
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04], relocation_variance: 0.01, relocation_units: m, appears_after: 25}
behaviours: ["REACHTOUCH(red)", "REACHTOUCH(blue)"]
