# Fitted from a physics trial (dexter_drake.app.physics_mode, --mode paper).
name: paper-fit-three-objects-trial0
reach_origins:
- [0.0, 0.4, 1.1]
- [0.0, -0.4, 1.1]
reach_radius: 1.0
camera:
  position: [0.0, 0.11, 1.5]
  target: [0.62, 0.0, 0.75]
  focal_length: 250.0
  image_size: [320.0, 240.0]
searchtrack:
  success_in_range: 0.95
  success_out_of_range: 0.0
  noise: [2.0, 2.0, 5.0, 5.0, 0.05]
  model_scale: [2.0, 2.0, 5.0, 5.0, 200.0]
reachtouch:
  success_in_range: 0.9833333333333333
  success_out_of_range: 0.1
  noise: [0.01, 0.01, 0.01, 0.0, 0.0, 0.0, 0.07598569134455994]
  model_scale: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.001]
