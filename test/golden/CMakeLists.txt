# SPDX-License-Identifier: BSD-3-Clause
# The golden replay (golden_replay.hpp): the test, and the program that
# writes its committed files (not run by ctest).
ballchain_test(test_golden_replay LABELS model golden)
target_include_directories(test_golden_replay PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
add_executable(make_golden_replay make_golden_replay.cpp)
target_link_libraries(make_golden_replay PRIVATE ballchain::core)
target_compile_options(make_golden_replay PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(make_golden_replay PRIVATE
  BALLCHAIN_TEST_DATA_DIR="${BALLCHAIN_TEST_DATA_DIR}"
  BALLCHAIN_CALIB_DIR="${BALLCHAIN_CALIB_DIR}")
