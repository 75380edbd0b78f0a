# SPDX-License-Identifier: BSD-3-Clause
# ballchain::simulation: everything that simulates a rig, in one place.
# Simulated rigs (a truth that differs from its setup file, read through
# datasheet noise and quantisation) for the analyses, the tests and
# ballchain_sim; the shape's trajectories (trajectory.hpp: minimum-jerk
# paths, the simulated boards' sweep); the field a simulated board's sensors
# see (chain_field_source.hpp, for the simavr board). The simulated hardware
# itself (MLX90393, the firmware in simavr) is sim/.
ballchain_library(simulation SOURCES simulated_rig.cpp chain_field_source.cpp PUBLIC ballchain::setup)
