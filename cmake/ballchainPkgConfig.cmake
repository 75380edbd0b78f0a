# SPDX-License-Identifier: BSD-3-Clause
# ballchain_pkg_config(<component> [REQUIRES pc...] [LIBS flags...]): writes
# and installs ballchain-<component>.pc, for builds without CMake:
#   cc app.cpp $(pkg-config --cflags --libs ballchain-model)
function(ballchain_pkg_config component)
  cmake_parse_arguments(arg "" "DESCRIPTION" "REQUIRES;LIBS;CFLAGS" ${ARGN})
  list(JOIN arg_REQUIRES " " requires)
  list(JOIN arg_LIBS " " libs)
  list(JOIN arg_CFLAGS " " cflags)
  set(pc ${PROJECT_BINARY_DIR}/pkgconfig/ballchain-${component}.pc)
  file(RELATIVE_PATH pc_to_prefix /prefix/${CMAKE_INSTALL_LIBDIR}/pkgconfig /prefix)
  file(WRITE ${pc}
"# Relocatable: the prefix is found from this file's own location.
prefix=\${pcfiledir}/${pc_to_prefix}
libdir=\${prefix}/${CMAKE_INSTALL_LIBDIR}
includedir=\${prefix}/${CMAKE_INSTALL_INCLUDEDIR}
datadir=\${prefix}/${CMAKE_INSTALL_DATADIR}

Name: ballchain-${component}
Description: ballchain ${component}: ${arg_DESCRIPTION}
Version: ${PROJECT_VERSION}
Requires: ${requires}
Cflags: -I\${includedir} ${cflags}
Libs: ${libs}
")
  install(FILES ${pc} DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
endfunction()
