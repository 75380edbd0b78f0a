# SPDX-License-Identifier: BSD-3-Clause
# ballchain::analysis: the paper's analyses (observability, sensitivity, the
# experiment) and the settings predictor, on simulated rigs.
ballchain_library(analysis SOURCES analysis.cpp PUBLIC ballchain::calibration ballchain::simulation)
