# SPDX-License-Identifier: BSD-3-Clause
# ballchain::setup: the files. The setup YAML (reading, validation, writing)
# and its conversion to the model's RigModel, the labelled field CSV, the
# MLX90393 datasheet tables, atomic file replacement. yaml-cpp is private.
ballchain_library(setup SOURCES setup.cpp channel_noise.cpp field_csv.cpp atomic_file.cpp
                  PUBLIC ballchain::model PRIVATE yaml-cpp)
# Where calib_file() looks: $BALLCHAIN_CALIB_DIR, the installed copy, this source tree.
target_sources(ballchain_setup PRIVATE calib_files.cpp)
target_compile_definitions(ballchain_setup PRIVATE
  BALLCHAIN_INSTALLED_CALIB_DIR="${CMAKE_INSTALL_PREFIX}/${BALLCHAIN_INSTALL_CALIB_DIR}"
  BALLCHAIN_SOURCE_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
