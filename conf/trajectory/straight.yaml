# Bikebot straight line X_d = v t, Y_d = 0
_target_: gpbal.trajectories.StraightLine
speed: 2.0
offset: 0.0
