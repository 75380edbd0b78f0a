# SPDX-License-Identifier: BSD-3-Clause
cmake_minimum_required(VERSION 3.22)
project(ballchain VERSION 0.1.0 LANGUAGES C CXX)

# ballchain: shape sensing of continuum robots from a chain of spherical
# magnets. One library per layer, each depending only on those below it
# (docs/architecture.md, checked by the layering test):
#   model -> setup -> simulation, calibration -> analysis   (ballchain::core: all five)
#   wire -> io -> lcm -> server
# A controller that only tracks links ballchain::model (Eigen and Ceres'
# TinySolver headers).

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_C_STANDARD 99)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(BALLCHAIN_BUILD_TESTS "Build the GoogleTest suite" ON)
option(BALLCHAIN_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(BALLCHAIN_BUILD_APPS "Build the command-line tools" ON)
option(BALLCHAIN_BUILD_HOST_IO "Build serial I/O, LCM adapters and the daemon" ON)
option(BALLCHAIN_BUILD_FIRMWARE "Build the Arduino firmware and the simavr board" ON)
option(BALLCHAIN_BUILD_VIEW "Build ballchain_view, the browser view (npm ci fetches three.js once)" ON)
# The nanobind module of the Python package (`pip install .` turns it on,
# with the options above off: pyproject.toml).
option(BALLCHAIN_BUILD_PYTHON "Build the Python module (python/)" OFF)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
include(cmake/ballchainPkgConfig.cmake)

# ballchain/version.hpp (part of ballchain::model) and the installed setup
# files (share/ballchain/calib, found by ballchain::calib_file()).
set(BALLCHAIN_GENERATED_INCLUDE_DIR ${PROJECT_BINARY_DIR}/generated/include)
configure_file(cmake/version.hpp.in ${BALLCHAIN_GENERATED_INCLUDE_DIR}/ballchain/version.hpp @ONLY)
install(FILES ${BALLCHAIN_GENERATED_INCLUDE_DIR}/ballchain/version.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/ballchain)
set(BALLCHAIN_INSTALL_CALIB_DIR ${CMAKE_INSTALL_DATADIR}/ballchain/calib)
install(DIRECTORY calib/ DESTINATION ${BALLCHAIN_INSTALL_CALIB_DIR} FILES_MATCHING PATTERN "*.yaml")

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Ceres 2.1 REQUIRED)
find_package(yaml-cpp REQUIRED)

set(BALLCHAIN_WARNINGS -Wall -Wextra -Wpedantic)

# ballchain_library(<layer> SOURCES ... [PUBLIC deps...] [PRIVATE deps...]):
# the static library ballchain::<layer> from src/<layer>, its headers in
# src/<layer>/include, installed and exported.
function(ballchain_library layer)
  cmake_parse_arguments(arg "" "" "SOURCES;PUBLIC;PRIVATE" ${ARGN})
  add_library(ballchain_${layer} STATIC ${arg_SOURCES})
  add_library(ballchain::${layer} ALIAS ballchain_${layer})
  set_target_properties(ballchain_${layer} PROPERTIES EXPORT_NAME ${layer})
  target_include_directories(ballchain_${layer} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_link_libraries(ballchain_${layer} PUBLIC ${arg_PUBLIC} PRIVATE ${arg_PRIVATE})
  target_compile_options(ballchain_${layer} PRIVATE ${BALLCHAIN_WARNINGS})
  install(TARGETS ballchain_${layer} EXPORT ballchainTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
          LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endfunction()

foreach(layer model setup simulation calibration analysis)
  add_subdirectory(src/${layer})
endforeach()
# ballchain::core: the five lower layers together (what 0.1 called core).
add_library(ballchain_core INTERFACE)
add_library(ballchain::core ALIAS ballchain_core)
set_target_properties(ballchain_core PROPERTIES EXPORT_NAME core)
target_link_libraries(ballchain_core INTERFACE ballchain::model ballchain::setup ballchain::simulation
                      ballchain::calibration ballchain::analysis)
install(TARGETS ballchain_core EXPORT ballchainTargets)

ballchain_pkg_config(model DESCRIPTION "field model, estimator, filter (header-heavy)"
                     REQUIRES eigen3 LIBS "-L\${libdir} -lballchain_model")
ballchain_pkg_config(setup DESCRIPTION "setup and field-data files" REQUIRES ballchain-model yaml-cpp
                     LIBS "-L\${libdir} -lballchain_setup"
                     CFLAGS "-DBALLCHAIN_PACKAGE_CALIB_DIR=\\\"\${datadir}/ballchain/calib\\\"")
ballchain_pkg_config(simulation DESCRIPTION "simulated rigs" REQUIRES ballchain-setup
                     LIBS "-L\${libdir} -lballchain_simulation")
ballchain_pkg_config(calibration DESCRIPTION "tare, region gains, model identification" REQUIRES ballchain-setup
                     LIBS "-L\${libdir} -lballchain_calibration -lceres")
ballchain_pkg_config(analysis DESCRIPTION "the paper's analyses"
                     REQUIRES ballchain-calibration ballchain-simulation
                     LIBS "-L\${libdir} -lballchain_analysis")
ballchain_pkg_config(core DESCRIPTION "model, setup, simulation, calibration and analysis"
                     REQUIRES ballchain-analysis)
if(BALLCHAIN_BUILD_APPS)
  find_package(CLI11 REQUIRED)
  find_package(nlohmann_json 3 REQUIRED)
  add_subdirectory(apps/common)
  add_subdirectory(apps/ballchain_analyze)
endif()
foreach(optional_dir src/wire firmware sim src/io src/lcm src/server apps/ballchain_server apps/ballchain_sim
                    apps/ballchain_simavr_board)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${optional_dir}/CMakeLists.txt)
    add_subdirectory(${optional_dir})
  endif()
endforeach()
add_subdirectory(apps/ballchain_view)  # the browser view (docs/view.md); needs LCM and npm

if(BALLCHAIN_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(BALLCHAIN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(test)
endif()
if(BALLCHAIN_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

# Exported package: find_package(ballchain CONFIG REQUIRED [COMPONENTS
# model setup simulation calibration analysis core wire io lcm server])
if(TARGET ballchain_lcm)
  set(BALLCHAIN_HAVE_LCM TRUE)
else()
  set(BALLCHAIN_HAVE_LCM FALSE)
endif()
install(EXPORT ballchainTargets NAMESPACE ballchain::
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ballchain)
configure_package_config_file(cmake/ballchainConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/ballchainConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ballchain
  PATH_VARS BALLCHAIN_INSTALL_CALIB_DIR)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/ballchainConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/ballchainConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/ballchainConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ballchain)
