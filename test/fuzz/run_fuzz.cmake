# Writes the golden frames (hex text) into a fresh binary seed corpus, then
# runs the fuzzer for RUNS executions (at most 60 s). Fails on any crash or
# sanitizer report. Fresh each time: libFuzzer adds the inputs it finds to
# the corpus directory, and a corpus that grew over earlier runs made each
# run slower than the last.
file(REMOVE_RECURSE ${CORPUS})
file(MAKE_DIRECTORY ${CORPUS})
file(GLOB hex_files ${GOLDEN}/*.hex)
foreach(f ${hex_files})
  file(READ ${f} text)
  string(REGEX REPLACE "[ \t\r\n]" "" text "${text}")
  get_filename_component(name ${f} NAME_WE)
  # Prefix byte: the decoder capacity (0xEF -> 240 bytes).
  set(text "ef${text}")
  string(LENGTH "${text}" len)
  math(EXPR last "${len} - 2")
  set(out "")
  foreach(i RANGE 0 ${last} 2)
    string(SUBSTRING "${text}" ${i} 2 h)
    math(EXPR v "0x${h}")
    if(v EQUAL 0)
      set(v 1)  # CMake strings cannot hold NUL; the fuzzer mutates it back
    endif()
    string(ASCII ${v} c)
    string(APPEND out "${c}")
  endforeach()
  file(WRITE ${CORPUS}/${name}.bin "${out}")
endforeach()
execute_process(COMMAND ${FUZZER} -runs=${RUNS} -max_total_time=60 -max_len=1024 -print_final_stats=1 ${CORPUS}
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
string(REGEX MATCH "stat::number_of_executed_units: *[0-9]+" execs "${err}")
message(STATUS "fuzz_wire_decoder: ${execs}")
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "fuzz_wire_decoder failed (${rc}):\n${err}")
endif()
