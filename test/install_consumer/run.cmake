# SPDX-License-Identifier: BSD-3-Clause
# Installs ballchain from BUILD_DIR into a private prefix, then builds and
# runs an outside project against every installed component (CMake package
# and pkg-config files) and the README's library example, extracted from
# README.md itself so the README cannot drift from the API.
file(REMOVE_RECURSE ${WORK_DIR})
set(prefix ${WORK_DIR}/prefix)
function(run what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${what} failed (${rc}):\n${out}\n${err}")
  endif()
  message(STATUS "${what}: ok ${out}")
endfunction()
run("install" ${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${prefix})

# The docs' whole-program examples: the ```cpp block after each marker
# <!-- readme-snippet: NAME --> (README.md's library example, and
# docs/shape_models.md's model of one's own), extracted so the docs cannot
# drift from the API.
function(extract_snippet file name out)
  file(READ ${SOURCE_DIR}/${file} text)
  string(FIND "${text}" "<!-- readme-snippet: ${name} -->" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "${file} has no <!-- readme-snippet: ${name} --> marker")
  endif()
  string(SUBSTRING "${text}" ${at} -1 rest)
  string(FIND "${rest}" "```cpp\n" open)
  string(FIND "${rest}" "\n```\n" close)
  if(open EQUAL -1 OR close EQUAL -1 OR close LESS open)
    message(FATAL_ERROR "${file}: no ```cpp block after the readme-snippet: ${name} marker")
  endif()
  math(EXPR start "${open} + 7")
  math(EXPR length "${close} - ${start} + 1")
  string(SUBSTRING "${rest}" ${start} ${length} snippet)
  file(WRITE ${out} "${snippet}")
endfunction()
extract_snippet(README.md library ${WORK_DIR}/readme_snippet.cpp)
extract_snippet(docs/shape_models.md shape-model ${WORK_DIR}/shape_model_snippet.cpp)

run("configure the consumer" ${CMAKE_COMMAND} -S ${SOURCE_DIR}/test/install_consumer/consumer -B ${WORK_DIR}/build
    -G ${GENERATOR} -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release -DWITH_LCM=${WITH_LCM}
    -DREADME_SNIPPET=${WORK_DIR}/readme_snippet.cpp -DSHAPE_MODEL_SNIPPET=${WORK_DIR}/shape_model_snippet.cpp)
run("build the consumer" ${CMAKE_COMMAND} --build ${WORK_DIR}/build)
# The installed package must not lean on the source tree: hide it from calib_file().
run("every component" ${CMAKE_COMMAND} -E env BALLCHAIN_CALIB_DIR= ${WORK_DIR}/build/consumer)
run("the README example" ${WORK_DIR}/build/readme_snippet)
run("the shape-model example (docs/shape_models.md)" ${WORK_DIR}/build/shape_model_snippet)
if(WITH_LCM)
  run("lcm" ${WORK_DIR}/build/consumer_lcm)
endif()

# pkg-config: the same example built with the installed (relocatable) .pc files only.
find_program(PKG_CONFIG pkg-config)
find_program(CXX_COMPILER c++)
if(PKG_CONFIG AND CXX_COMPILER)
  set(ENV{PKG_CONFIG_PATH} ${prefix}/lib/pkgconfig)
  execute_process(COMMAND ${PKG_CONFIG} --cflags --libs ballchain-setup
                  RESULT_VARIABLE rc OUTPUT_VARIABLE flags OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "pkg-config ballchain-setup failed: ${err}")
  endif()
  separate_arguments(flags UNIX_COMMAND "${flags}")
  run("pkg-config build" ${CXX_COMPILER} -std=c++17 -O1 ${WORK_DIR}/readme_snippet.cpp -o ${WORK_DIR}/readme_pc ${flags})
  run("pkg-config example" ${WORK_DIR}/readme_pc)
  set(pcs model setup simulation calibration analysis core wire io)
  if(WITH_LCM)
    list(APPEND pcs lcm server)
  endif()
  foreach(pc ${pcs})
    run("pkg-config ballchain-${pc}" ${PKG_CONFIG} --exists --print-errors ballchain-${pc})
  endforeach()
endif()
