# SPDX-License-Identifier: BSD-3-Clause
# ballchain_view: the live 3D view in the browser (docs/view.md). The page
# (web/) uses three.js from npm (package.json, package-lock.json with no
# registry URLs: .npmrc), installed with `npm ci` into this build folder at
# build time; the page's files and three.js' modules are staged in
# share/ballchain/view of the build tree and installed to the same place.
if(NOT TARGET ballchain_lcm OR NOT BALLCHAIN_BUILD_APPS OR NOT BALLCHAIN_BUILD_VIEW)
  return()
endif()
find_program(BALLCHAIN_NPM npm)
if(NOT BALLCHAIN_NPM)
  message(WARNING "view: npm not found; ballchain_view and its test are skipped (install nodejs with npm)")
  return()
endif()

# npm ci in the build tree: the source tree gets no node_modules.
set(npm_dir ${CMAKE_CURRENT_BINARY_DIR}/npm)
set(npm_stamp ${npm_dir}/node_modules/.package-lock.json)
set(npm_inputs ${CMAKE_CURRENT_SOURCE_DIR}/package.json ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json
               ${CMAKE_CURRENT_SOURCE_DIR}/.npmrc)
add_custom_command(
  OUTPUT ${npm_stamp}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${npm_dir}
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${npm_inputs} ${npm_dir}
  COMMAND ${BALLCHAIN_NPM} ci --prefer-offline --no-audit --no-fund --loglevel=error
  WORKING_DIRECTORY ${npm_dir}
  DEPENDS ${npm_inputs}
  COMMENT "npm ci: three.js (the page) and playwright-core (the view test)"
  VERBATIM)
set(BALLCHAIN_VIEW_NODE_MODULES ${npm_dir}/node_modules CACHE INTERNAL "node_modules of the view (playwright-core)")

# The served folder: the page and the three.js modules it imports.
set(BALLCHAIN_VIEW_INSTALL_SUBDIR ${CMAKE_INSTALL_DATADIR}/ballchain/view)
set(web_dir ${PROJECT_BINARY_DIR}/${BALLCHAIN_VIEW_INSTALL_SUBDIR})
set(page_files index.html view.js plot.js style.css)
set(three_files build/three.module.js build/three.core.js examples/jsm/controls/OrbitControls.js)
set(staged "")
set(page_sources "")
foreach(f ${page_files})
  list(APPEND page_sources ${CMAKE_CURRENT_SOURCE_DIR}/web/${f})
  list(APPEND staged ${web_dir}/${f})
endforeach()
set(three_sources "")
foreach(f ${three_files})
  list(APPEND three_sources ${npm_dir}/node_modules/three/${f})
  get_filename_component(name ${f} NAME)
  list(APPEND staged ${web_dir}/${name})
endforeach()
add_custom_command(
  OUTPUT ${staged} ${web_dir}/three-LICENSE.txt
  COMMAND ${CMAKE_COMMAND} -E make_directory ${web_dir}
  COMMAND ${CMAKE_COMMAND} -E copy ${page_sources} ${three_sources} ${web_dir}
  COMMAND ${CMAKE_COMMAND} -E copy ${npm_dir}/node_modules/three/LICENSE ${web_dir}/three-LICENSE.txt
  DEPENDS ${page_sources} ${npm_stamp}
  COMMENT "view: staging the page in ${BALLCHAIN_VIEW_INSTALL_SUBDIR}"
  VERBATIM)
add_custom_target(ballchain_view_web DEPENDS ${staged})

add_executable(ballchain_view main.cpp http_server.cpp listen_socket.cpp lcm_input.cpp snapshot.cpp stream_state.cpp
                              web_files.cpp)
add_dependencies(ballchain_view ballchain_view_web)
target_link_libraries(ballchain_view PRIVATE ballchain::lcm ballchain::app_support CLI11::CLI11
                                             nlohmann_json::nlohmann_json Threads::Threads)
target_compile_options(ballchain_view PRIVATE ${BALLCHAIN_WARNINGS})
# Where find_web_dir() looks (web_files.hpp): beside the executable, the install prefix, this build tree.
target_compile_definitions(ballchain_view PRIVATE
  BALLCHAIN_VIEW_INSTALL_SUBDIR="${BALLCHAIN_VIEW_INSTALL_SUBDIR}"
  BALLCHAIN_INSTALLED_VIEW_DIR="${CMAKE_INSTALL_PREFIX}/${BALLCHAIN_VIEW_INSTALL_SUBDIR}"
  BALLCHAIN_BUILD_TREE_VIEW_DIR="${web_dir}")
install(TARGETS ballchain_view RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${web_dir}/ DESTINATION ${BALLCHAIN_VIEW_INSTALL_SUBDIR})
