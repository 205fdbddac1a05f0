# EIC baseline (Getz) on the robot's nominal model; gains per robot in conf/robot/*.yaml.
defaults:
  - eic_schema
k0: ${robot.eic_gains.k0}
k1: ${robot.eic_gains.k1}
k_p: ${robot.eic_gains.k_p}
k_d: ${robot.eic_gains.k_d}
eps: ${robot.eic_gains.eps}
feedforward: true
