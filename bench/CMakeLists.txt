# SPDX-License-Identifier: BSD-3-Clause
# Google Benchmark programs. Run Release, pinned to one core:
#   taskset -c 0 build/release/bench/bench_field_model
function(ballchain_benchmark name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ballchain::core benchmark::benchmark ${ARGN})
  target_compile_options(${name} PRIVATE ${BALLCHAIN_WARNINGS})
  target_compile_definitions(${name} PRIVATE BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
endfunction()

ballchain_benchmark(bench_field_model)
ballchain_benchmark(bench_estimator)
ballchain_benchmark(bench_filter)
