# SPDX-License-Identifier: BSD-3-Clause
if(NOT TARGET ballchain_view)
  return()
endif()
# The HTTP server against hostile clients (label "view", view_http_guard.py):
# page requests beside reconnecting half-open connections and event streams,
# and the Host check (DNS rebinding), on the real ballchain_view with LCM
# over memq:// (no network namespace needed). The slots test makes a few
# hundred connections a second and measures how many page requests are
# served: alone.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  foreach(part slots host)
    add_test(NAME view_http_${part}
      COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/view_http_guard.py ${part}
              $<TARGET_FILE:ballchain_view> ${PROJECT_SOURCE_DIR}/calib/paper_config_I.yaml)
    set_tests_properties(view_http_${part} PROPERTIES LABELS "view" TIMEOUT 60)
  endforeach()
  set_tests_properties(view_http_slots PROPERTIES RUN_SERIAL TRUE)
endif()

# The browser view in a real browser (label "view"): sim + server + view on
# real LCM in a private network namespace (test/server/netns_run.sh),
# Debian's headless Chromium driven by playwright-core (from the view's
# package-lock.json; no browser is downloaded). The screenshot lands in this
# build folder; docs/view.md says how to regenerate docs/figures/view.png.
if(NOT TARGET ballchain_server OR NOT TARGET ballchain_sim)
  return()
endif()
find_program(BALLCHAIN_NODE node)
find_program(BALLCHAIN_CHROMIUM chromium PATHS /usr/bin NO_DEFAULT_PATH)
find_program(BALLCHAIN_LCM_LOGGER lcm-logger)
if(NOT BALLCHAIN_NODE OR NOT BALLCHAIN_CHROMIUM OR NOT BALLCHAIN_LCM_LOGGER)
  message(STATUS "view: node, /usr/bin/chromium or lcm-logger not found; the browser test is skipped (scripts/deps.sh)")
  return()
endif()
add_test(NAME view_in_browser
  COMMAND ${PROJECT_SOURCE_DIR}/test/server/netns_run.sh ${BALLCHAIN_NODE}
          ${CMAKE_CURRENT_SOURCE_DIR}/view_in_browser.mjs --bin-dir ${PROJECT_BINARY_DIR}
          --setup ${PROJECT_SOURCE_DIR}/calib/paper_config_I.yaml --node-modules ${BALLCHAIN_VIEW_NODE_MODULES}
          --out ${CMAKE_CURRENT_BINARY_DIR} --lcm-logger ${BALLCHAIN_LCM_LOGGER})
# Real processes at real rates and a software-rendering browser: alone.
set_tests_properties(view_in_browser PROPERTIES LABELS "view" TIMEOUT 120 RUN_SERIAL TRUE)
