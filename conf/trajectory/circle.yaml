# Bikebot circle, radius about 3.8 m at 2 m/s
_target_: gpbal.trajectories.Circle
radius: 3.8
speed: 2.0
