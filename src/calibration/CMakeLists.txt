# SPDX-License-Identifier: BSD-3-Clause
# ballchain::calibration: tare, the paper's region gains, and model
# identification with ceres::Problem (the one user of libceres).
ballchain_library(calibration SOURCES calibration.cpp tare.cpp region_gains.cpp model_identification.cpp PUBLIC ballchain::setup PRIVATE Ceres::ceres)
