# SPDX-License-Identifier: BSD-3-Clause
# ballchain_app_support: what every command-line program's main() shares
# (--version, the usage-error line and exit code, loading the setup file,
# the last-resort exception guard, glog quieted).
add_library(ballchain_app_support STATIC app_support.cpp)
add_library(ballchain::app_support ALIAS ballchain_app_support)
target_include_directories(ballchain_app_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ballchain_app_support PUBLIC ballchain::setup CLI11::CLI11)
# glog: libceres logs through it; app_support initialises it once (quiet).
target_link_libraries(ballchain_app_support PRIVATE glog::glog)
target_compile_options(ballchain_app_support PRIVATE ${BALLCHAIN_WARNINGS})
# The version: ballchain/version.hpp (generated from project(VERSION), part of ballchain::model).
