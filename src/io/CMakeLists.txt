# SPDX-License-Identifier: BSD-3-Clause
# ballchain::io: the host side of the sensor board's serial link. A POSIX
# serial port (termios raw 8N1, poll() with timeouts, unplug detection) and a
# frame stream over the shared wire decoder that converts counts to tesla and
# keeps per-stream statistics. No LCM, no estimator: see src/lcm for those.
if(NOT BALLCHAIN_BUILD_HOST_IO)
  message(STATUS "io: BALLCHAIN_BUILD_HOST_IO is OFF, skipping serial I/O, LCM and the daemon")
  return()
endif()
if(NOT TARGET ballchain_wire)
  message(STATUS "io: ballchain::wire is missing, skipping host I/O")
  return()
endif()
add_library(ballchain_io STATIC serial_port.cpp frame_stream.cpp)
add_library(ballchain::io ALIAS ballchain_io)
set_target_properties(ballchain_io PROPERTIES EXPORT_NAME io)
target_include_directories(ballchain_io PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                           $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(ballchain_io PUBLIC ballchain::wire)
target_compile_options(ballchain_io PRIVATE ${BALLCHAIN_WARNINGS})
install(TARGETS ballchain_io EXPORT ballchainTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
ballchain_pkg_config(io DESCRIPTION "serial port and frame stream (POSIX)" REQUIRES ballchain-wire
                     LIBS "-L\${libdir} -lballchain_io")
