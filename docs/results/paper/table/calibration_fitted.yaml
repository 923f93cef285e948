# Fitted from a physics trial (dexter_drake.app.physics_mode, --mode paper).
name: paper-fit-table-trial0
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
  success_in_range: 1.0
  success_out_of_range: 0.0
  noise: [2.0, 2.0, 1.3287417364415166, 0.18689133658611293, 1.1514482796990654e-05]
  model_scale: [2.0, 2.0, 5.0, 5.0, 200.0]
reachtouch:
  success_in_range: 1.0
  success_out_of_range: 0.1
  noise: [0.01, 0.01, 0.01, 0.0011209150184665832, 6.02645198955314e-05, 2.2982072479861086e-06,
    1.0690690867804936e-05]
  model_scale: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.001]
