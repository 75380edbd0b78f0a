# ballchain::server: the engine of the ballchain_server daemon, above
# ballchain::lcm (message conversion). Split into units tested on their own
# (test/server): the frame ring between the reader and the worker thread,
# the sensor map, the latency statistics and the rate-limited log; server.cpp
# wires them to the serial reader, the replay, the LCM input and the
# estimator.
#
# Not ballchain_library(): its target would be ballchain_server, the name of
# the daemon's executable, and like ballchain::lcm (build-tree generated
# headers, pkg-config LCM) it is not part of the exported package.
if(NOT TARGET ballchain_lcm)
  return()
endif()
add_library(ballchain_server_engine STATIC server.cpp frame_ring.cpp sensor_map.cpp latency_stats.cpp log.cpp)
add_library(ballchain::server ALIAS ballchain_server_engine)
target_include_directories(ballchain_server_engine PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
find_package(Threads REQUIRED)
target_link_libraries(ballchain_server_engine PUBLIC ballchain::lcm ballchain::core ballchain::io Threads::Threads)
target_compile_options(ballchain_server_engine PRIVATE ${BALLCHAIN_WARNINGS})
