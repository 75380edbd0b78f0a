# SPDX-License-Identifier: BSD-3-Clause
# Tests of the analyses and calibration (ballchain/analysis.hpp,
# calibration.hpp) and of their ballchain_analyze subcommands. References:
# the paper's numbers (docs/design.md section 2) and synthetic truth generated
# inside each test with fixed seeds.

ballchain_test(test_observability LABELS analysis)
ballchain_test(test_sensitivity LABELS analysis)
ballchain_test(test_calibration LABELS analysis)
ballchain_test(test_experiment LABELS analysis)
ballchain_test(test_noise LABELS analysis)
ballchain_test(test_settings LABELS analysis)
ballchain_test(test_options LABELS analysis)
if(TARGET ballchain_analyze)
  ballchain_test(test_analysis_cli LABELS analysis CLI)
endif()
