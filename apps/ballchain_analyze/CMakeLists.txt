# SPDX-License-Identifier: BSD-3-Clause
# ballchain_analyze: thin command-line front end over ballchain::core.
add_executable(ballchain_analyze
  main.cpp
  subcommand.cpp
  output.cpp
  field_command.cpp
  estimate_command.cpp
  observability_command.cpp
  sensitivity_command.cpp
  experiment_command.cpp
  tare_command.cpp
  calibrate_command.cpp
  settings_command.cpp
)
target_link_libraries(ballchain_analyze PRIVATE ballchain::core ballchain::app_support CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_options(ballchain_analyze PRIVATE ${BALLCHAIN_WARNINGS})
install(TARGETS ballchain_analyze RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
