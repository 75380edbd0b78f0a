# SPDX-License-Identifier: BSD-3-Clause
# ballchain_simavr_board: the real firmware ELF in simavr (sim/) with
# simulated MLX90393s fed by the forward model along a trajectory
# (ballchain::simulation), its UART on a pty.
if(NOT TARGET ballchain_simavr OR NOT TARGET ballchain_wire OR NOT BALLCHAIN_BUILD_APPS)
  return()
endif()
add_executable(ballchain_simavr_board main.cpp)
target_link_libraries(ballchain_simavr_board PRIVATE ballchain_simavr ballchain::simulation ballchain::wire
                      ballchain::app_support CLI11::CLI11 ${BALLCHAIN_UTIL_LIBRARY})
target_compile_options(ballchain_simavr_board PRIVATE ${BALLCHAIN_WARNINGS})
target_compile_definitions(ballchain_simavr_board PRIVATE BALLCHAIN_FIRMWARE_ELF_DEFAULT="${BALLCHAIN_FIRMWARE_ELF}")
