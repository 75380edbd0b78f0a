# SPDX-License-Identifier: BSD-3-Clause
# Host I/O (ballchain::io): frame stream against the golden frames and
# hand-computed fields, serial port on real ptys.
if(NOT TARGET ballchain_io)
  return()
endif()
add_executable(test_io test_frame_stream.cpp test_serial_port.cpp)
target_link_libraries(test_io PRIVATE ballchain::io GTest::gtest_main)
target_compile_options(test_io PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(test_io PRIVATE BALLCHAIN_WIRE_GOLDEN_DIR="${PROJECT_SOURCE_DIR}/test/data/wire")
gtest_discover_tests(test_io DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "io")
