# SPDX-License-Identifier: BSD-3-Clause
# ballchain::server: the engine of the ballchain_server daemon, above
# ballchain::lcm (message conversion). Split into units tested on their own
# (test/server): the frame ring between the reader and the worker thread,
# the sensor map, the latency statistics and the rate-limited log. Private
# to the engine: the readers (serial_reader.cpp with the settings handshake,
# lcm_reader.cpp, log_replay.cpp; reader.hpp), the worker (worker.cpp, with
# frame_estimator.cpp); server.cpp wires them.
#
# Not ballchain_library(): its target would be ballchain_server, the name of
# the daemon's executable; the library is ballchain_server_engine, exported
# as ballchain::server.
if(NOT TARGET ballchain_lcm)
  return()
endif()
add_library(ballchain_server_engine STATIC server.cpp worker.cpp frame_estimator.cpp serial_reader.cpp
            settings_sync.cpp lcm_reader.cpp log_replay.cpp wire_text.cpp frame_ring.cpp sensor_map.cpp
            latency_stats.cpp log.cpp recorded_frames.cpp)
add_library(ballchain::server ALIAS ballchain_server_engine)
target_include_directories(ballchain_server_engine PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
find_package(Threads REQUIRED)
target_link_libraries(ballchain_server_engine PUBLIC ballchain::lcm ballchain::core ballchain::io Threads::Threads)
target_compile_options(ballchain_server_engine PRIVATE ${BALLCHAIN_WARNINGS})

# Installed and exported as ballchain::server (the daemon's engine for an
# embedding program: ServerOptions::log routes its lines).
set_target_properties(ballchain_server_engine PROPERTIES EXPORT_NAME server)
target_include_directories(ballchain_server_engine PUBLIC $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
install(TARGETS ballchain_server_engine EXPORT ballchainTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
ballchain_pkg_config(server DESCRIPTION "the ballchain_server engine" REQUIRES ballchain-lcm
                     LIBS "-L\\${libdir} -lballchain_server_engine")
