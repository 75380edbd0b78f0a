# ballchain_app_support: what every command-line program's main() shares
# (--version, the usage-error line and exit code, loading the setup file).
add_library(ballchain_app_support STATIC app_support.cpp)
add_library(ballchain::app_support ALIAS ballchain_app_support)
target_include_directories(ballchain_app_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ballchain_app_support PUBLIC ballchain::setup CLI11::CLI11)
target_compile_options(ballchain_app_support PRIVATE ${BALLCHAIN_WARNINGS})
# Only this file sees the version: a new version rebuilds one object.
target_compile_definitions(ballchain_app_support PRIVATE BALLCHAIN_VERSION="${PROJECT_VERSION}")
