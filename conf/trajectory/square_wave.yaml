# Furuta, paper Section VI-B: theta_1d = 0.6 sgn(sin t) (rad)
_target_: gpbal.trajectories.SquareWave
amplitude: 0.6
omega: 1.0
