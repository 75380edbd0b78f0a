# SPDX-License-Identifier: BSD-3-Clause
# ballchain::analysis: the paper's analyses (observability, sensitivity, the
# experiment) and the settings predictor, on simulated rigs (and their
# trajectories: ballchain::simulation), one source per analysis.
ballchain_library(analysis SOURCES observability.cpp sensitivity.cpp experiment.cpp settings.cpp PUBLIC ballchain::calibration ballchain::simulation)
