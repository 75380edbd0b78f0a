# SPDX-License-Identifier: BSD-3-Clause
# The simulated hardware: simulated MLX90393 (no dependencies) and the simavr
# harness running the real firmware ELF. The program on top of them,
# ballchain_simavr_board, is apps/ballchain_simavr_board.
add_library(ballchain_sim_mlx STATIC mlx90393_model.cpp)
add_library(ballchain::sim_mlx ALIAS ballchain_sim_mlx)
target_include_directories(ballchain_sim_mlx PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(ballchain_sim_mlx PRIVATE ${BALLCHAIN_WARNINGS})

set(BALLCHAIN_SIMAVR_AVAILABLE OFF CACHE INTERNAL "simavr harness built")
if(NOT BALLCHAIN_BUILD_FIRMWARE)
  message(STATUS "sim: BALLCHAIN_BUILD_FIRMWARE is OFF, skipping the simavr board")
  return()
endif()
# Debian's simavr.pc is broken: find the library and headers directly.
find_path(BALLCHAIN_SIMAVR_INCLUDE_DIR simavr/sim_avr.h)
find_library(BALLCHAIN_SIMAVR_LIBRARY simavr)
find_library(BALLCHAIN_SIMAVRPARTS_LIBRARY simavrparts)
find_library(BALLCHAIN_UTIL_LIBRARY util)
find_package(Threads)
if(NOT BALLCHAIN_SIMAVR_INCLUDE_DIR OR NOT BALLCHAIN_SIMAVR_LIBRARY OR NOT BALLCHAIN_SIMAVRPARTS_LIBRARY
   OR NOT BALLCHAIN_UTIL_LIBRARY OR NOT Threads_FOUND)
  message(STATUS "sim: libsimavr not found (apt-get install libsimavr-dev); skipping the simavr board")
  return()
endif()
if(NOT BALLCHAIN_FIRMWARE_ELF)
  message(STATUS "sim: the firmware is not built (see firmware/); skipping the simavr board")
  return()
endif()

add_library(ballchain_simavr STATIC simavr_board.cpp)
add_library(ballchain::simavr ALIAS ballchain_simavr)
target_include_directories(ballchain_simavr PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(ballchain_simavr SYSTEM PRIVATE ${BALLCHAIN_SIMAVR_INCLUDE_DIR}
                           ${BALLCHAIN_SIMAVR_INCLUDE_DIR}/simavr)
target_link_libraries(ballchain_simavr PUBLIC ballchain_sim_mlx ${BALLCHAIN_SIMAVR_LIBRARY}
                      ${BALLCHAIN_SIMAVRPARTS_LIBRARY} ${BALLCHAIN_UTIL_LIBRARY} Threads::Threads)
target_compile_options(ballchain_simavr PRIVATE ${BALLCHAIN_WARNINGS})
add_dependencies(ballchain_simavr ballchain_firmware)
set(BALLCHAIN_SIMAVR_AVAILABLE ON CACHE INTERNAL "simavr harness built")
