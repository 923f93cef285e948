# The head layer at the camera rate, 2 ms after each camera sample (perception 1 ms
# after it): the alternative measured in docs/control_basis.md, "Why these rates".
name: head_10hz
control: {head: {period: 0.1, offset: 0.002, perception_offset: 0.001}}
