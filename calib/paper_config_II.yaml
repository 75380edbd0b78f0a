# Config II of the paper: the straight chain runs parallel to the sensor plane, 150 mm above it;
# phi = 0 bends toward the sensors, phi = 180 deg away.
# Pittiglio, Donder, Dupont, "Continuum Robot Shape Estimation Using Magnetic
# Ball Chains"; docs/design.md section 2. SI units: m, T, A m^2. Rotations are
# given as three rows.
name: paper_config_II
chain:
  num_balls: 10
  ball_diameter_m: 0.00635
  remanence_T: 1.32          # N42: mu = Br V / mu0 = 0.1408 A m^2 per ball
world_T_base:
  position_m: [0.0, 0.0, 0.150]
  rotation: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]   # columns x_B = -z_W, y_B = +y_W, z_B = +x_W
sensors:                     # p_sj = 40.5 mm (cos(j pi/2), sin(j pi/2), 0), world_R_sensor = I
  - {name: s0, i2c_address: 0x0C, position_m: [0.0405, 0.0, 0.0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
  - {name: s1, i2c_address: 0x0D, position_m: [0.0, 0.0405, 0.0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
  - {name: s2, i2c_address: 0x0E, position_m: [-0.0405, 0.0, 0.0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
  - {name: s3, i2c_address: 0x0F, position_m: [0.0, -0.0405, 0.0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
