# Bikebot sinusoid, about 0.8 m peak to peak (paper Section VI-B 2)
_target_: gpbal.trajectories.Sinusoid
speed: 2.0
amplitude: 0.4
period: 3.5
