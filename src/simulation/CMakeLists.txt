# SPDX-License-Identifier: BSD-3-Clause
# ballchain::simulation: simulated rigs (a truth that differs from its setup
# file, read through datasheet noise and quantisation) for the analyses, the
# tests and ballchain_sim.
ballchain_library(simulation SOURCES simulated_rig.cpp PUBLIC ballchain::setup)
