# SPDX-License-Identifier: BSD-3-Clause
# ballchain_sim: a simulated sensor board on a pty (the firmware's frames
# from the forward model), with its ground truth on LCM.
if(NOT TARGET ballchain_lcm OR NOT BALLCHAIN_BUILD_APPS)
  return()
endif()
add_executable(ballchain_sim main.cpp)
# ballchain::simulation: the sweep (trajectory.hpp), defined once for this and the simavr board.
target_link_libraries(ballchain_sim PRIVATE ballchain::lcm ballchain::simulation ballchain::wire ballchain::app_support
                      CLI11::CLI11)
target_compile_options(ballchain_sim PRIVATE ${BALLCHAIN_WARNINGS})
install(TARGETS ballchain_sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
