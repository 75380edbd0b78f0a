# SPDX-License-Identifier: BSD-3-Clause
# ballchain_server: the daemon, a thin executable over ballchain::server::Server.
if(NOT TARGET ballchain_server_engine OR NOT BALLCHAIN_BUILD_APPS)
  return()
endif()
add_executable(ballchain_server main.cpp)
target_link_libraries(ballchain_server PRIVATE ballchain::server ballchain::app_support CLI11::CLI11)
target_compile_options(ballchain_server PRIVATE ${BALLCHAIN_WARNINGS})
install(TARGETS ballchain_server RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The demo's live view (scripts/demo.sh): estimates against the truth.
add_executable(ballchain_monitor monitor.cpp)
target_link_libraries(ballchain_monitor PRIVATE ballchain::lcm ballchain::app_support CLI11::CLI11)
target_compile_options(ballchain_monitor PRIVATE ${BALLCHAIN_WARNINGS})
install(TARGETS ballchain_monitor RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
