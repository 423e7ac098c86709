# The control arm of adaptive sampling (src/sampling/uniform.py): the same rounds and warm
# starts, each round's trajectories the fixed training set's next ones.
name: uniform
initial: 8
per_round: 4
