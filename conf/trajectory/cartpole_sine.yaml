# Cart-pole: x_d = 0.15 sin 2t (m), peak acceleration 0.6 m/s^2 (a balance angle of ~3.5 deg)
_target_: gpbal.trajectories.CompositeSine
a1: 0.15
w1: 2.0
a2: 0.0
w2: 1.0
