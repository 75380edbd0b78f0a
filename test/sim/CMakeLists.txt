# SPDX-License-Identifier: BSD-3-Clause
# Tests of the MLX90393 driver (host, fake bus) and of the firmware running
# in simavr (label simavr).
if(TARGET ballchain_sim_mlx)
  add_executable(test_mlx90393_driver test_mlx90393_driver.cpp
    ${PROJECT_SOURCE_DIR}/firmware/ballchain_board/src/mlx90393/mlx90393.cpp)
  target_include_directories(test_mlx90393_driver PRIVATE ${PROJECT_SOURCE_DIR}/firmware/ballchain_board/src/mlx90393)
  target_link_libraries(test_mlx90393_driver PRIVATE ballchain_sim_mlx GTest::gtest_main)
  target_compile_options(test_mlx90393_driver PRIVATE ${BALLCHAIN_WARNINGS})
  gtest_discover_tests(test_mlx90393_driver DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "firmware")

  # The simulated MLX90393 alone against the datasheet's numbers.
  add_executable(test_mlx90393_model test_mlx90393_model.cpp)
  target_link_libraries(test_mlx90393_model PRIVATE ballchain_sim_mlx GTest::gtest_main)
  target_compile_options(test_mlx90393_model PRIVATE ${BALLCHAIN_WARNINGS})
  gtest_discover_tests(test_mlx90393_model DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "firmware")
endif()

if(BALLCHAIN_SIMAVR_AVAILABLE AND TARGET ballchain_wire)
  add_executable(test_simavr_board test_simavr_board.cpp)
  target_link_libraries(test_simavr_board PRIVATE ballchain_simavr ballchain::simulation ballchain::wire
                        GTest::gtest_main)
  target_compile_options(test_simavr_board PRIVATE ${BALLCHAIN_WARNINGS})
  target_compile_definitions(test_simavr_board PRIVATE
    BALLCHAIN_FIRMWARE_ELF="${BALLCHAIN_FIRMWARE_ELF}"
    BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
  add_dependencies(test_simavr_board ballchain_firmware)
  # Each scenario runs 1-4 s of emulated time (about 0.3 s of wall time per
  # emulated second on one core); no assertion is on wall time.
  gtest_discover_tests(test_simavr_board DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "simavr" TIMEOUT 120)

  # The documented frame-rate measurement (firmware/README.md "Measured
  # rate"); not a test.
  add_executable(measure_firmware_rate measure_firmware_rate.cpp)
  target_link_libraries(measure_firmware_rate PRIVATE ballchain_simavr ballchain::simulation ballchain::wire)
  target_compile_options(measure_firmware_rate PRIVATE ${BALLCHAIN_WARNINGS})
  target_compile_definitions(measure_firmware_rate PRIVATE
    BALLCHAIN_FIRMWARE_ELF="${BALLCHAIN_FIRMWARE_ELF}"
    BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
  add_dependencies(measure_firmware_rate ballchain_firmware)
endif()

# Firmware size budget: flash <= 75% of 32 KB, static RAM <= 75% of 2 KB
# (serial and Wire buffers included).
if(BALLCHAIN_FIRMWARE_ELF AND BALLCHAIN_AVR_SIZE)
  add_test(NAME firmware_size_budget
    COMMAND ${CMAKE_COMMAND} -DAVR_SIZE=${BALLCHAIN_AVR_SIZE} -DELF=${BALLCHAIN_FIRMWARE_ELF}
            -DFLASH_MAX=24576 -DRAM_MAX=1536 -P ${PROJECT_SOURCE_DIR}/firmware/check_size.cmake)
  set_tests_properties(firmware_size_budget PROPERTIES LABELS "firmware")
endif()

if(TARGET ballchain_simavr_board AND TARGET ballchain_wire)
  add_executable(test_simavr_tool test_simavr_tool.cpp)
  # sweep_gamma and the core's estimator, for the sweep test.
  target_link_libraries(test_simavr_tool PRIVATE ballchain::core ballchain::wire GTest::gtest_main)
  target_compile_options(test_simavr_tool PRIVATE ${BALLCHAIN_WARNINGS})
  target_compile_definitions(test_simavr_tool PRIVATE
    BALLCHAIN_SIMAVR_TOOL="$<TARGET_FILE:ballchain_simavr_board>"
    BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
  add_dependencies(test_simavr_tool ballchain_simavr_board)
  # RUN_SERIAL: the tool is paced to real time and its reader must keep up
  # (no assertion is on wall time; serial just keeps the pty drained).
  gtest_discover_tests(test_simavr_tool DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "simavr" TIMEOUT 120 RUN_SERIAL TRUE)
endif()
