# SPDX-License-Identifier: BSD-3-Clause
# ballchain::lcm: the LCM side of the host. Message types generated from
# lcmtypes/ballchain/*.lcm into the build tree (C++ headers; Python modules
# for scripts; a jar of Java classes for lcm-spy when javac exists), the
# adapters between ballchain types and messages (convert.cpp). The Python
# messages are the package ballchain.msg (cmake/ballchainLcmPython.cmake), as
# in the Python package (python/). The daemon's
# engine is ballchain::server (src/server), above this layer.
#
# Debian's LCM 1.3.1 ships no CMake config: pkg-config `lcm` (needs glib's
# .pc from libglib2.0-dev) and lcm-gen through add_custom_command.
if(NOT BALLCHAIN_BUILD_HOST_IO OR NOT TARGET ballchain_io)
  return()
endif()
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(BALLCHAIN_LCM QUIET IMPORTED_TARGET lcm)
endif()
find_program(BALLCHAIN_LCM_GEN lcm-gen)
if(NOT BALLCHAIN_LCM_FOUND OR NOT BALLCHAIN_LCM_GEN)
  message(WARNING "lcm: LCM not found (pkg-config lcm: ${BALLCHAIN_LCM_FOUND}, lcm-gen: ${BALLCHAIN_LCM_GEN}). "
                  "ballchain_server, ballchain_sim and their tests are skipped. Install with: "
                  "apt-get install liblcm-dev liblcm-bin liblcm-java libglib2.0-dev (or scripts/deps.sh)")
  return()
endif()
message(STATUS "lcm: LCM ${BALLCHAIN_LCM_VERSION}, lcm-gen ${BALLCHAIN_LCM_GEN}")

set(BALLCHAIN_LCM_TYPES raw_field_t shape_t status_t)
set(types_dir ${PROJECT_SOURCE_DIR}/lcmtypes/ballchain)
set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(lcm_files "")
set(cpp_headers "")
set(java_files "")
foreach(t ${BALLCHAIN_LCM_TYPES})
  list(APPEND lcm_files ${types_dir}/${t}.lcm)
  list(APPEND cpp_headers ${gen_dir}/cpp/ballchain/${t}.hpp)
  list(APPEND java_files ${gen_dir}/java/ballchain/${t}.java)
endforeach()
add_custom_command(
  OUTPUT ${cpp_headers}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${gen_dir}/cpp
  COMMAND ${BALLCHAIN_LCM_GEN} --cpp --cpp-hpath ${gen_dir}/cpp ${lcm_files}
  DEPENDS ${lcm_files}
  COMMENT "lcm-gen: C++ types of package ballchain"
  VERBATIM)
include(${PROJECT_SOURCE_DIR}/cmake/ballchainLcmPython.cmake)
ballchain_lcm_python_messages(${gen_dir}/python ${BALLCHAIN_LCM_GEN} py_files ${lcm_files})
add_custom_target(ballchain_lcmtypes_gen DEPENDS ${cpp_headers} ${py_files})
# The directory to put on sys.path for `import ballchain.msg` (build tree).
set(BALLCHAIN_LCM_PYTHON_DIR ${gen_dir}/python CACHE INTERNAL "Generated Python LCM types (ballchain.msg)")

# Java types for lcm-spy: one jar, when a JDK is present.
find_program(BALLCHAIN_JAVAC javac)
find_program(BALLCHAIN_JAR jar)
find_file(BALLCHAIN_LCM_JAR lcm.jar PATHS /usr/share/java /usr/local/share/java NO_DEFAULT_PATH)
if(BALLCHAIN_JAVAC AND BALLCHAIN_JAR AND BALLCHAIN_LCM_JAR)
  set(jar_file ${gen_dir}/ballchain_lcmtypes.jar)
  add_custom_command(
    OUTPUT ${jar_file}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${gen_dir}/java ${gen_dir}/classes
    COMMAND ${CMAKE_COMMAND} -E make_directory ${gen_dir}/java ${gen_dir}/classes
    COMMAND ${BALLCHAIN_LCM_GEN} --java --jpath ${gen_dir}/java ${lcm_files}
    COMMAND ${BALLCHAIN_JAVAC} -nowarn -source 8 -target 8 -cp ${BALLCHAIN_LCM_JAR} -d ${gen_dir}/classes
            ${java_files}
    COMMAND ${BALLCHAIN_JAR} cf ${jar_file} -C ${gen_dir}/classes .
    DEPENDS ${lcm_files}
    COMMENT "lcm-gen + javac: ballchain_lcmtypes.jar for lcm-spy"
    VERBATIM)
  add_custom_target(ballchain_lcmtypes_jar ALL DEPENDS ${jar_file})
  set(BALLCHAIN_LCM_TYPES_JAR ${jar_file} CACHE INTERNAL "Jar of the Java LCM types")
else()
  message(STATUS "lcm: javac, jar or lcm.jar not found; no jar of Java types (lcm-spy will not decode)")
  set(BALLCHAIN_LCM_TYPES_JAR "" CACHE INTERNAL "Jar of the Java LCM types")
endif()

add_library(ballchain_lcm STATIC convert.cpp)
add_library(ballchain::lcm ALIAS ballchain_lcm)
add_dependencies(ballchain_lcm ballchain_lcmtypes_gen)
target_include_directories(ballchain_lcm PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${gen_dir}/cpp>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
find_package(Threads REQUIRED)
target_link_libraries(ballchain_lcm PUBLIC ballchain::core ballchain::io PkgConfig::BALLCHAIN_LCM Threads::Threads)
target_compile_options(ballchain_lcm PRIVATE ${BALLCHAIN_WARNINGS})

# Installed: the library, its headers and the generated C++ message headers
# (ballchain/*_t.hpp), the .lcm files, the Python messages (ballchain.msg
# under share/ballchain/python, for PYTHONPATH when the Python package is not
# installed) and the jar for lcm-spy.
set_target_properties(ballchain_lcm PROPERTIES EXPORT_NAME lcm)
install(TARGETS ballchain_lcm EXPORT ballchainTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${cpp_headers} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/ballchain)
install(FILES ${lcm_files} DESTINATION ${CMAKE_INSTALL_DATADIR}/ballchain/lcmtypes)
install(FILES ${py_files} DESTINATION ${CMAKE_INSTALL_DATADIR}/ballchain/python/ballchain/msg)
if(BALLCHAIN_LCM_TYPES_JAR)
  install(FILES ${BALLCHAIN_LCM_TYPES_JAR} DESTINATION ${CMAKE_INSTALL_DATADIR}/ballchain/java)
endif()
ballchain_pkg_config(lcm DESCRIPTION "LCM messages and adapters" REQUIRES ballchain-io ballchain-core lcm
                     LIBS "-L\${libdir} -lballchain_lcm -pthread")
