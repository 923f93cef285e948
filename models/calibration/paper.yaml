# Sampled-world calibration for the paper's setting (Hart 2009, Sec. IV: "the probabilistic
# models learned in the real trial ... to generate realistic samples").
# The paper gives no numbers for these; they are estimates for Dexter (see
# docs/interpretation.md) and can be refitted from robot runs with
# dexter_drake.sampled_world.fit_calibration.
name: paper
# Shoulder centres (m) and how far from one a hand can touch (WAM: 0.91 m flange + hand).
reach_origins: [[0.0, 0.4, 1.1], [0.0, -0.4, 1.1]]
reach_radius: 1.0
# Left camera of the BiSight head at rest, looking at the table centre.
camera: {position: [0.0, 0.11, 1.50], target: [0.62, 0.0, 0.75], focal_length: 250.0, image_size: [320.0, 240.0]}
# SEARCHTRACK f_s = [u, v (px), u_dot, v_dot (px/s), area (px^2)].
# noise: std per feature; the area entry is relative. model_scale: resolution units.
searchtrack:
  success_in_range: 0.95
  success_out_of_range: 0.0
  noise: [2.0, 2.0, 5.0, 5.0, 0.05]
  model_scale: [2.0, 2.0, 5.0, 5.0, 200.0]
# REACHTOUCH f_r = [x, y, z (m), x_dot, y_dot, z_dot (m/s), volume (m^3)].
reachtouch:
  success_in_range: 0.9
  success_out_of_range: 0.1
  noise: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.05]
  model_scale: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.001]
