# SPDX-License-Identifier: BSD-3-Clause
# libFuzzer targets, one per input format: the wire decoder and the host
# frame stream, the setup YAML, the field CSV and the replay of an LCM log.
# Built with clang (-fsanitize=fuzzer,address,undefined) whatever the
# project's compiler is, from the sources they test (the system's yaml-cpp
# and LCM are linked as they are, uninstrumented). ctest runs each briefly
# (label fuzz, at most 20 s each on a fresh seed copy); the long runs are in
# docs/reliability.md.
if(NOT TARGET ballchain_io)
  return()
endif()
find_program(BALLCHAIN_CLANG clang)
find_program(BALLCHAIN_CLANGXX clang++)
if(NOT BALLCHAIN_CLANG OR NOT BALLCHAIN_CLANGXX)
  message(STATUS "fuzz: clang not found (apt-get install clang); no fuzz target")
  return()
endif()
set(wire_dir ${PROJECT_SOURCE_DIR}/firmware/ballchain_board/src/wire)
set(fuzz_flags -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
    -I${wire_dir} -I${CMAKE_BINARY_DIR}/src/wire/include -I${PROJECT_SOURCE_DIR}/src/io/include)
set(fuzz_exe ${CMAKE_CURRENT_BINARY_DIR}/fuzz_wire_decoder)
add_custom_command(
  OUTPUT ${fuzz_exe}
  COMMAND ${BALLCHAIN_CLANG} -std=c99 -g -O1 -fsanitize=fuzzer-no-link,address,undefined -I${wire_dir}
          -c ${wire_dir}/ballchain_wire.c -o ${CMAKE_CURRENT_BINARY_DIR}/ballchain_wire_fuzz.o
  COMMAND ${BALLCHAIN_CLANGXX} -std=c++17 ${fuzz_flags}
          ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_wire_decoder.cpp ${PROJECT_SOURCE_DIR}/src/io/frame_stream.cpp
          ${CMAKE_CURRENT_BINARY_DIR}/ballchain_wire_fuzz.o -o ${fuzz_exe}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_wire_decoder.cpp ${PROJECT_SOURCE_DIR}/src/io/frame_stream.cpp
          ${PROJECT_SOURCE_DIR}/src/io/include/ballchain/io/frame_stream.hpp
          ${wire_dir}/ballchain_wire.c ${wire_dir}/ballchain_wire.h
  COMMENT "clang libFuzzer: fuzz_wire_decoder"
  VERBATIM)

# Setup YAML and field CSV: the setup library's sources (and the model's
# headers), yaml-cpp from the system.
get_target_property(eigen_inc Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
get_target_property(ceres_inc Ceres::ceres INTERFACE_INCLUDE_DIRECTORIES)
set(setup_dir ${PROJECT_SOURCE_DIR}/src/setup)
set(setup_flags -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
    -I${setup_dir}/include -I${PROJECT_SOURCE_DIR}/src/model/include -I${BALLCHAIN_GENERATED_INCLUDE_DIR})
foreach(dir ${eigen_inc} ${ceres_inc})
  if(NOT dir MATCHES "^/usr/include/?$")  # -isystem /usr/include breaks the C++ headers' #include_next
    list(APPEND setup_flags -isystem ${dir})
  endif()
endforeach()
file(GLOB setup_headers ${setup_dir}/include/ballchain/*.hpp ${PROJECT_SOURCE_DIR}/src/model/include/ballchain/*.hpp)
set(fuzz_setup_exe ${CMAKE_CURRENT_BINARY_DIR}/fuzz_setup_yaml)
add_custom_command(
  OUTPUT ${fuzz_setup_exe}
  COMMAND ${BALLCHAIN_CLANGXX} -std=c++17 ${setup_flags} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_setup_yaml.cpp
          ${setup_dir}/setup.cpp ${setup_dir}/channel_noise.cpp ${setup_dir}/atomic_file.cpp -lyaml-cpp
          -o ${fuzz_setup_exe}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_setup_yaml.cpp ${setup_dir}/setup.cpp ${setup_dir}/channel_noise.cpp
          ${setup_dir}/atomic_file.cpp ${setup_headers}
  COMMENT "clang libFuzzer: fuzz_setup_yaml"
  VERBATIM)
set(fuzz_csv_exe ${CMAKE_CURRENT_BINARY_DIR}/fuzz_field_csv)
add_custom_command(
  OUTPUT ${fuzz_csv_exe}
  COMMAND ${BALLCHAIN_CLANGXX} -std=c++17 ${setup_flags} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_field_csv.cpp
          ${setup_dir}/field_csv.cpp ${setup_dir}/atomic_file.cpp -o ${fuzz_csv_exe}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_field_csv.cpp ${setup_dir}/field_csv.cpp ${setup_dir}/atomic_file.cpp
          ${setup_dir}/include/ballchain/field_csv.hpp ${setup_dir}/include/ballchain/atomic_file.hpp
  COMMENT "clang libFuzzer: fuzz_field_csv"
  VERBATIM)

set(fuzz_targets ${fuzz_exe} ${fuzz_setup_exe} ${fuzz_csv_exe})

# The replay path: RecordedFrames (src/server) under LCM's LogFile, with the
# generated message types; LCM from the system.
if(TARGET ballchain_server_engine)
  set(server_dir ${PROJECT_SOURCE_DIR}/src/server)
  set(fuzz_replay_exe ${CMAKE_CURRENT_BINARY_DIR}/fuzz_replay_log)
  add_custom_command(
    OUTPUT ${fuzz_replay_exe}
    COMMAND ${BALLCHAIN_CLANGXX} -std=c++17 ${fuzz_flags} -I${server_dir}/include -I${PROJECT_SOURCE_DIR}/src/lcm/include
            -I${CMAKE_BINARY_DIR}/src/lcm/gen/cpp ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_replay_log.cpp
            ${server_dir}/recorded_frames.cpp -llcm -o ${fuzz_replay_exe}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_replay_log.cpp ${server_dir}/recorded_frames.cpp
            ${server_dir}/include/ballchain/server/recorded_frames.hpp
            ${server_dir}/include/ballchain/server/frame_ring.hpp
            ${PROJECT_SOURCE_DIR}/src/io/include/ballchain/io/frame_stream.hpp
            ${PROJECT_SOURCE_DIR}/src/io/include/ballchain/io/board_clock.hpp
            ${PROJECT_SOURCE_DIR}/src/lcm/include/ballchain/lcm/decode_checked.hpp
            ${PROJECT_SOURCE_DIR}/lcmtypes/ballchain/raw_field_t.lcm
    COMMENT "clang libFuzzer: fuzz_replay_log"
    VERBATIM)
  list(APPEND fuzz_targets ${fuzz_replay_exe})
endif()

add_custom_target(ballchain_fuzz_targets ALL DEPENDS ${fuzz_targets})
add_dependencies(ballchain_fuzz_targets ballchain_wire)  # its forwarding header
if(TARGET ballchain_lcmtypes_gen)
  add_dependencies(ballchain_fuzz_targets ballchain_lcmtypes_gen)  # raw_field_t.hpp
endif()

# Seed corpus: the golden frames as binary.
set(corpus ${CMAKE_CURRENT_BINARY_DIR}/corpus)
add_test(NAME fuzz_wire_decoder_short
  COMMAND ${CMAKE_COMMAND} -DFUZZER=${fuzz_exe} -DCORPUS=${corpus}
          -DGOLDEN=${PROJECT_SOURCE_DIR}/test/data/wire -DRUNS=300000
          -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.cmake)
set_tests_properties(fuzz_wire_decoder_short PROPERTIES LABELS "fuzz" TIMEOUT 120)

# Seeds: the shipped setups; a few CSVs written by run_fuzz.cmake.
add_test(NAME fuzz_setup_yaml_short
  COMMAND ${CMAKE_COMMAND} -DFUZZER=${fuzz_setup_exe} -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/corpus_setup
          "-DSEED_FILES=${PROJECT_SOURCE_DIR}/calib/paper_config_I.yaml;${PROJECT_SOURCE_DIR}/calib/paper_config_II.yaml"
          -DRUNS=100000 -DMAX_TIME=15 -DMAX_LEN=4096
          -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.cmake)
add_test(NAME fuzz_field_csv_short
  COMMAND ${CMAKE_COMMAND} -DFUZZER=${fuzz_csv_exe} -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/corpus_csv
          -DCSV_SEEDS=ON -DRUNS=300000 -DMAX_TIME=15 -DMAX_LEN=1024
          -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.cmake)
set_tests_properties(fuzz_setup_yaml_short fuzz_field_csv_short PROPERTIES LABELS "fuzz" TIMEOUT 60)

if(TARGET ballchain_server_engine)
  add_test(NAME fuzz_replay_log_short
    COMMAND ${CMAKE_COMMAND} -E env BALLCHAIN_FUZZ_SEED_DIR=${CMAKE_CURRENT_BINARY_DIR}/corpus_replay
            ${CMAKE_COMMAND} -DFUZZER=${fuzz_replay_exe} -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/corpus_replay
            -DRUNS=100000 -DMAX_TIME=15 -DMAX_LEN=2048
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.cmake)
  set_tests_properties(fuzz_replay_log_short PROPERTIES LABELS "fuzz" TIMEOUT 60)
endif()
