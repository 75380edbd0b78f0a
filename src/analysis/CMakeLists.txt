# SPDX-License-Identifier: BSD-3-Clause
# ballchain::analysis: the paper's analyses (observability, sensitivity, the
# experiment) and the settings predictor, on simulated rigs: one source per
# analysis; path.hpp holds the trajectories the experiment and the settings
# predictor share.
ballchain_library(analysis SOURCES observability.cpp sensitivity.cpp experiment.cpp settings.cpp PUBLIC ballchain::calibration ballchain::simulation)
