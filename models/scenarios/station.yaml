# The station alone: Dexter, the green table and the three balls at rest.
name: station
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04]}
  - {name: yellow_ball, colour: yellow, shape: ball, position: [0.58, 0.0, 0.79], size: [0.04]}
  - {name: blue_ball, colour: blue, shape: ball, position: [0.50, -0.22, 0.79], size: [0.04]}
