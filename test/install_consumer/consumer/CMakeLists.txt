# SPDX-License-Identifier: BSD-3-Clause
cmake_minimum_required(VERSION 3.22)
project(ballchain_consumer LANGUAGES C CXX)
# An outside project against the installed package: every component, and the
# README's library example (README_SNIPPET) and docs/shape_models.md's
# (SHAPE_MODEL_SNIPPET), extracted by run.cmake.
set(CMAKE_CXX_STANDARD 17)
set(components model setup simulation calibration analysis core wire io)
if(WITH_LCM)
  list(APPEND components lcm server)
endif()
find_package(ballchain 0.1 CONFIG REQUIRED COMPONENTS ${components})
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE ballchain::model ballchain::setup ballchain::simulation
                      ballchain::calibration ballchain::analysis ballchain::io ballchain::wire)
target_compile_definitions(consumer PRIVATE CALIB_DIR="${ballchain_CALIB_DIR}")
if(WITH_LCM)
  add_executable(consumer_lcm main_lcm.cpp)
  target_link_libraries(consumer_lcm PRIVATE ballchain::lcm ballchain::server)
endif()
add_executable(readme_snippet ${README_SNIPPET})
target_link_libraries(readme_snippet PRIVATE ballchain::model ballchain::setup)
add_executable(shape_model_snippet ${SHAPE_MODEL_SNIPPET})
target_link_libraries(shape_model_snippet PRIVATE ballchain::model ballchain::setup)
