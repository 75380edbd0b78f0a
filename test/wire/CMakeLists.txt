# SPDX-License-Identifier: BSD-3-Clause
# Host tests of the wire protocol (ballchain::wire) against golden frames
# written independently by test/data/wire/make_golden.py.
if(NOT TARGET ballchain_wire)
  return()
endif()
add_executable(test_wire test_wire.cpp)
target_link_libraries(test_wire PRIVATE ballchain::wire GTest::gtest_main)
target_compile_options(test_wire PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(test_wire PRIVATE
  BALLCHAIN_WIRE_GOLDEN_DIR="${PROJECT_SOURCE_DIR}/test/data/wire")
gtest_discover_tests(test_wire DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "wire")

# The setup file's settings rule (ballchain::core) against the wire's.
add_executable(test_settings_rule test_settings_rule.cpp)
target_link_libraries(test_settings_rule PRIVATE ballchain::core ballchain::wire GTest::gtest_main)
target_compile_options(test_settings_rule PRIVATE ${BALLCHAIN_WARNINGS})
gtest_discover_tests(test_settings_rule DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "wire")

# The header must also be clean C99 on its own.
add_library(test_wire_c99 OBJECT test_wire_c99.c)
target_link_libraries(test_wire_c99 PRIVATE ballchain::wire)
set_target_properties(test_wire_c99 PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(test_wire_c99 PRIVATE ${BALLCHAIN_WARNINGS} -Werror)
add_dependencies(test_wire test_wire_c99)
