# SPDX-License-Identifier: BSD-3-Clause
# ballchain_server and ballchain_sim, end to end over real ptys and LCM.
# Cross-process tests use udpm on loopback inside a private network
# namespace (netns_run.sh), so they need no multicast route on the machine
# and never send a packet off it; each test also has its own port and
# channel prefix. The LCM adapters are tested in process over memq://.
# The server engine's units (src/server), each on its own, in process.
if(TARGET ballchain_server_engine)
  foreach(unit test_frame_ring test_sensor_map test_latency_stats test_rate_limited_log)
    add_executable(${unit} ${unit}.cpp)
    target_link_libraries(${unit} PRIVATE ballchain::server GTest::gtest_main)
    target_compile_options(${unit} PRIVATE ${BALLCHAIN_WARNINGS})
    gtest_discover_tests(${unit} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "server")
  endforeach()
endif()

if(NOT TARGET ballchain_server OR NOT TARGET ballchain_sim)
  return()
endif()
add_executable(test_lcm_convert test_lcm_convert.cpp)
target_link_libraries(test_lcm_convert PRIVATE ballchain::lcm GTest::gtest_main)
target_compile_options(test_lcm_convert PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(test_lcm_convert PRIVATE BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
gtest_discover_tests(test_lcm_convert DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "server")

add_executable(test_server_e2e test_server_e2e.cpp process.cpp)
target_link_libraries(test_server_e2e PRIVATE ballchain::lcm GTest::gtest_main)
target_compile_options(test_server_e2e PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(test_server_e2e PRIVATE
  BALLCHAIN_SERVER_EXE="$<TARGET_FILE:ballchain_server>"
  BALLCHAIN_SIM_EXE="$<TARGET_FILE:ballchain_sim>"
  BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
# The recipes of docs/host.md use LCM's own tools when they are installed.
find_program(BALLCHAIN_LCM_LOGGER lcm-logger)
find_program(BALLCHAIN_LCM_LOGPLAYER lcm-logplayer)
target_compile_definitions(test_server_e2e PRIVATE
  BALLCHAIN_LCM_LOGGER="${BALLCHAIN_LCM_LOGGER}" BALLCHAIN_LCM_LOGPLAYER="${BALLCHAIN_LCM_LOGPLAYER}")
add_dependencies(test_server_e2e ballchain_server ballchain_sim)
# The firmware ELF in simavr behind the server, when it is built.
if(TARGET ballchain_simavr_board)
  target_compile_definitions(test_server_e2e PRIVATE BALLCHAIN_SIMAVR_TOOL="$<TARGET_FILE:ballchain_simavr_board>")
  add_dependencies(test_server_e2e ballchain_simavr_board)
else()
  target_compile_definitions(test_server_e2e PRIVATE BALLCHAIN_SIMAVR_TOOL="")
endif()
set_target_properties(test_server_e2e PROPERTIES CROSSCOMPILING_EMULATOR ${CMAKE_CURRENT_SOURCE_DIR}/netns_run.sh)
# Real processes at real rates: run alone, so the rest of the suite does not
# starve them (the 500 Hz test counts frames).
gtest_discover_tests(test_server_e2e DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "server" TIMEOUT 60 RUN_SERIAL TRUE)

# Throughput and latency (docs/performance.md) are measured, not asserted
# (timing depends on the machine's load): build/release/test/server/measure_throughput
# --rates 2000,3000,5000 --seconds 3 (run it inside test/server/netns_run.sh
# where there is no multicast route).
add_executable(measure_throughput measure_throughput.cpp process.cpp)
target_link_libraries(measure_throughput PRIVATE ballchain::lcm)
target_compile_options(measure_throughput PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(measure_throughput PRIVATE
  BALLCHAIN_SERVER_EXE="$<TARGET_FILE:ballchain_server>"
  BALLCHAIN_SIM_EXE="$<TARGET_FILE:ballchain_sim>"
  BALLCHAIN_CALIB_DIR="${PROJECT_SOURCE_DIR}/calib")
add_dependencies(measure_throughput ballchain_server ballchain_sim)

# lcm-spy finds our types: the jar's classes decode every channel through
# lcm.spy.LCMTypeDatabase (what lcm-spy uses), live from sim + server;
# scripts/print_shapes.py (the Python example) decodes the shapes.
find_program(BALLCHAIN_JAVA java)
if(BALLCHAIN_LCM_TYPES_JAR AND BALLCHAIN_JAVA)
  add_test(NAME lcm_spy_decodes_the_channels
    COMMAND ${CMAKE_COMMAND} -E env PRINT_SHAPES=${PROJECT_SOURCE_DIR}/scripts/print_shapes.py
            PYTHON_TYPES=${BALLCHAIN_LCM_PYTHON_DIR}
            ${CMAKE_CURRENT_SOURCE_DIR}/netns_run.sh ${CMAKE_CURRENT_SOURCE_DIR}/lcm_spy_types.sh
            $<TARGET_FILE:ballchain_sim> $<TARGET_FILE:ballchain_server> ${PROJECT_SOURCE_DIR}/calib/paper_config_I.yaml
            ${BALLCHAIN_LCM_TYPES_JAR} ${BALLCHAIN_LCM_JAR} ${BALLCHAIN_JAVAC} ${BALLCHAIN_JAVA})
  set_tests_properties(lcm_spy_decodes_the_channels PROPERTIES LABELS "server" TIMEOUT 60)
endif()
