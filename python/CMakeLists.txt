# SPDX-License-Identifier: BSD-3-Clause
# The Python package `ballchain`: the nanobind module ballchain._ballchain
# (bindings of ballchain::core, python/src), its type stubs, the LCM messages
# as ballchain.msg and the setup files, all in the install component
# `python` (the wheel's; pyproject.toml). The pure-Python modules in
# python/ballchain are put in the wheel by scikit-build-core.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
# nanobind's CMake package sits in its pip package (a build requirement).
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE
                RESULT_VARIABLE nanobind_found)
if(NOT nanobind_found EQUAL 0)
  message(FATAL_ERROR "python: nanobind is not installed for ${Python_EXECUTABLE} (pip install nanobind)")
endif()
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_ballchain NB_STATIC NOMINSIZE
  src/module.cpp
  src/arrays.cpp
  src/bind_setup.cpp
  src/bind_model.cpp
  src/bind_estimation.cpp
  src/bind_analysis.cpp)
target_link_libraries(_ballchain PRIVATE ballchain::core)
target_compile_options(_ballchain PRIVATE ${BALLCHAIN_WARNINGS})
install(TARGETS _ballchain LIBRARY DESTINATION ballchain COMPONENT python)

# Stubs for editors, from the built module (imported as a top-level module).
nanobind_add_stub(_ballchain_stub
  MODULE _ballchain
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/_ballchain.pyi
  PYTHON_PATH $<TARGET_FILE_DIR:_ballchain>
  DEPENDS _ballchain)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_ballchain.pyi DESTINATION ballchain COMPONENT python)

# ballchain.msg: the LCM messages, generated from lcmtypes/ by lcm-gen.
find_program(BALLCHAIN_LCM_GEN lcm-gen)
if(NOT BALLCHAIN_LCM_GEN)
  message(FATAL_ERROR "python: lcm-gen not found (apt-get install liblcm-bin, or scripts/deps.sh); "
                      "it generates ballchain.msg")
endif()
include(${PROJECT_SOURCE_DIR}/cmake/ballchainLcmPython.cmake)
file(GLOB lcm_files CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/lcmtypes/ballchain/*.lcm)
ballchain_lcm_python_messages(${CMAKE_CURRENT_BINARY_DIR}/gen ${BALLCHAIN_LCM_GEN} msg_files ${lcm_files})
add_custom_target(ballchain_python_msg ALL DEPENDS ${msg_files})
install(FILES ${msg_files} DESTINATION ballchain/msg COMPONENT python)

# The setup files that ship with ballchain: ballchain.calib_file(name).
install(DIRECTORY ${PROJECT_SOURCE_DIR}/calib/ DESTINATION ballchain/calib COMPONENT python
        FILES_MATCHING PATTERN "*.yaml")
