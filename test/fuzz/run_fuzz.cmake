# SPDX-License-Identifier: BSD-3-Clause
# Writes a fresh seed corpus, then runs FUZZER for RUNS executions (at most
# MAX_TIME s, default 60; inputs up to MAX_LEN bytes, default 1024). Fails
# on any crash or sanitizer report. Fresh each time: libFuzzer adds the
# inputs it finds to the corpus directory, and a corpus that grew over
# earlier runs made each run slower than the last. Seeds: GOLDEN (a folder
# of wire frames as hex text), SEED_FILES (files copied as they are),
# CSV_SEEDS (field CSVs written here; the first byte is the sensor count);
# a fuzzer may also write its own into CORPUS at start (fuzz_replay_log).
if(NOT MAX_TIME)
  set(MAX_TIME 60)
endif()
if(NOT MAX_LEN)
  set(MAX_LEN 1024)
endif()
get_filename_component(fuzzer_name ${FUZZER} NAME)
file(REMOVE_RECURSE ${CORPUS})
file(MAKE_DIRECTORY ${CORPUS})
foreach(f ${SEED_FILES})
  file(COPY ${f} DESTINATION ${CORPUS})
endforeach()
if(CSV_SEEDS)
  # Byte 1: one sensor (the target takes 1 + byte % 8).
  string(ASCII 8 one)
  file(WRITE ${CORPUS}/labelled.csv
       "${one}phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n# comment\n30,90,1e-5,-2e-6,3.5e-5\n,,1e-6,nan,2e-6\n")
  file(WRITE ${CORPUS}/timed.csv
       "${one}t_s,phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n0.002,0,0,1e-5,1e-5,1e-5\n0.004,,,2e-5,2e-5,2e-5\n")
endif()
set(hex_files "")
if(GOLDEN)
  file(GLOB hex_files ${GOLDEN}/*.hex)
endif()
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
execute_process(COMMAND ${FUZZER} -runs=${RUNS} -max_total_time=${MAX_TIME} -max_len=${MAX_LEN}
                        -print_final_stats=1 ${CORPUS}
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
string(REGEX MATCH "stat::number_of_executed_units: *[0-9]+" execs "${err}")
message(STATUS "${fuzzer_name}: ${execs}")
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "${fuzzer_name} failed (${rc}):\n${err}")
endif()
