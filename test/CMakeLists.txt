# SPDX-License-Identifier: BSD-3-Clause
find_package(GTest REQUIRED)
include(GoogleTest)

set(BALLCHAIN_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)
set(BALLCHAIN_CALIB_DIR ${PROJECT_SOURCE_DIR}/calib)

# ballchain_test(NAME [LABELS label...] [LIBS lib...] [CLI]): one GoogleTest
# program per module, NAME.cpp in the calling folder, linked to
# ballchain::core; CLI also gives it the ballchain_analyze executable.
# Subfolders (test/analysis, ...) use the same function.
function(ballchain_test name)
  cmake_parse_arguments(ARG "CLI" "" "LABELS;LIBS" ${ARGN})
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ballchain::core GTest::gtest_main ${ARG_LIBS})
  target_compile_options(${name} PRIVATE ${BALLCHAIN_WARNINGS})
  target_compile_definitions(${name} PRIVATE
    BALLCHAIN_TEST_DATA_DIR="${BALLCHAIN_TEST_DATA_DIR}"
    BALLCHAIN_CALIB_DIR="${BALLCHAIN_CALIB_DIR}")
  if(ARG_CLI)
    target_link_libraries(${name} PRIVATE nlohmann_json::nlohmann_json)
    target_compile_definitions(${name} PRIVATE BALLCHAIN_ANALYZE_EXE="$<TARGET_FILE:ballchain_analyze>")
    target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/test)
    add_dependencies(${name} ballchain_analyze)
  endif()
  if(ARG_LABELS)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "${ARG_LABELS}")
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  endif()
endfunction()

# The model suites (label "model"): scripts/test.sh also runs them in Debug
# (the debug presets build and run just these).
ballchain_test(test_dipole LABELS model)
ballchain_test(test_chain_kinematics LABELS model)
ballchain_test(test_field_model LABELS model)
ballchain_test(test_shape_models LABELS model)
ballchain_test(test_channel_screen LABELS model)
ballchain_test(test_shape_prior LABELS model)
ballchain_test(test_optional_jacobian LABELS model)
ballchain_test(test_setup LABELS model)
ballchain_test(test_estimator_options LABELS model)
ballchain_test(test_field_csv LABELS model)
ballchain_test(test_shape_estimator LABELS model)
ballchain_test(test_estimator_no_malloc LABELS model)
ballchain_test(test_shape_filter LABELS model)
ballchain_test(test_shape_filter_no_malloc LABELS model)
# The allocation counter replaces operator new and malloc for the whole
# program: linked into these two only.
foreach(t test_estimator_no_malloc test_shape_filter_no_malloc)
  target_sources(${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/allocation_counter.cpp)
  target_include_directories(${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
endforeach()
if(TARGET ballchain_analyze)
  ballchain_test(test_analyze_cli CLI)
  ballchain_test(test_analyze_filter_cli CLI)
endif()

# The layers include downwards only (cmake/check_layers.cmake).
add_test(NAME layering COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
         -P ${PROJECT_SOURCE_DIR}/cmake/check_layers.cmake)

# An outside project finds the installed package: every component, the
# pkg-config files and the README's example (test/install_consumer/run.cmake).
add_test(NAME install_and_consume
  COMMAND ${CMAKE_COMMAND}
    -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
    -DBUILD_DIR=${PROJECT_BINARY_DIR}
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/install_consumer
    -DGENERATOR=${CMAKE_GENERATOR}
    -DWITH_LCM=$<IF:$<TARGET_EXISTS:ballchain_lcm>,ON,OFF>
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install_consumer/run.cmake)
set_tests_properties(install_and_consume PROPERTIES LABELS "install" TIMEOUT 600)

# The README's command 1 as a user runs it, for a few seconds (its build is
# a no-op by the time ctest runs): the estimates reach the monitor, and with
# --view the page's address is printed. demo.sh builds build/release, so only
# there.
if(PROJECT_BINARY_DIR STREQUAL "${PROJECT_SOURCE_DIR}/build/release" AND TARGET ballchain_server
   AND TARGET ballchain_sim)
  set(demo ${PROJECT_SOURCE_DIR}/scripts/demo.sh)
  add_test(NAME demo_runs
    COMMAND bash -c "out=$(\"$0\" --seconds 3 2>&1) || { echo \"$out\"; exit 1; }; echo \"$out\"; grep -Eq 'monitor: filter \\(SHAPE\\): [1-9][0-9]* estimates' <<<\"$out\"" ${demo})
  set_tests_properties(demo_runs PROPERTIES LABELS "demo" TIMEOUT 300 RUN_SERIAL TRUE)
  # Killed with SIGKILL (no trap runs), the demo's programs go with it.
  add_test(NAME demo_dies_with_its_children COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/demo_kill_test.sh ${demo})
  set_tests_properties(demo_dies_with_its_children PROPERTIES LABELS "demo" TIMEOUT 300 RUN_SERIAL TRUE)
  if(TARGET ballchain_view)
    add_test(NAME demo_view_runs
      COMMAND bash -c "out=$(\"$0\" --view --view-port 0 --seconds 3 2>&1) || { echo \"$out\"; exit 1; }; echo \"$out\"; grep -Eq '^view: http://127.0.0.1:[0-9]+/$' <<<\"$out\"" ${demo})
    set_tests_properties(demo_view_runs PROPERTIES LABELS "demo" TIMEOUT 300 RUN_SERIAL TRUE)
  endif()
endif()

# Tests of the other components live with their own CMakeLists.
foreach(sub golden wire sim io server fuzz analysis view)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()

# Every program answers --version alone, "NAME VERSION" and exit 0
# (apps/common); the LCM and simavr programs only where they are built.
foreach(program ballchain_analyze ballchain_sim ballchain_server ballchain_monitor ballchain_view
                ballchain_simavr_board)
  if(TARGET ${program})
    add_test(NAME version_${program}
      COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:${program}> "-DEXPECTED=${program} ${PROJECT_VERSION}"
              -P ${CMAKE_CURRENT_SOURCE_DIR}/check_version.cmake)
    set_tests_properties(version_${program} PROPERTIES LABELS "version")
  endif()
endforeach()
