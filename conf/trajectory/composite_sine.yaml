# Furuta, paper Section VI-B: theta_1d = 0.6 sin t + 0.4 sin 4t (rad)
_target_: gpbal.trajectories.CompositeSine
a1: 0.6
w1: 1.0
a2: 0.4
w2: 4.0
