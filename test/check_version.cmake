# SPDX-License-Identifier: BSD-3-Clause
# One program's --version (apps/common): alone on the command line (no
# --setup, no subcommand) it prints "NAME VERSION" and exits 0.
# Run: cmake -DPROGRAM=<exe> -DEXPECTED="<name> <version>" -P test/check_version.cmake
execute_process(COMMAND ${PROGRAM} --version
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err TIMEOUT 30)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "${PROGRAM} --version: exit ${rc}, stderr: ${err}")
endif()
if(NOT out STREQUAL "${EXPECTED}\n")
  message(FATAL_ERROR "${PROGRAM} --version printed '${out}', expected '${EXPECTED}'")
endif()
if(NOT err STREQUAL "")
  message(FATAL_ERROR "${PROGRAM} --version wrote to stderr: ${err}")
endif()
