# SPDX-License-Identifier: BSD-3-Clause
# The Arduino firmware, built by arduino-mk (firmware/ballchain_board/Makefile)
# into this build tree. Target ballchain_firmware; the ELF's path is
# BALLCHAIN_FIRMWARE_ELF (used by sim/ and the simavr tests). Skipped with a
# message when BALLCHAIN_BUILD_FIRMWARE is OFF or the AVR tools are missing.
set(BALLCHAIN_FIRMWARE_ELF "" CACHE INTERNAL "Firmware ELF for simavr")
if(NOT BALLCHAIN_BUILD_FIRMWARE)
  message(STATUS "firmware: BALLCHAIN_BUILD_FIRMWARE is OFF, skipping")
  return()
endif()

find_program(BALLCHAIN_AVR_GCC avr-gcc)
find_program(BALLCHAIN_AVR_SIZE avr-size)
find_program(BALLCHAIN_MAKE NAMES make gmake)
set(BALLCHAIN_ARDUINO_DIR /usr/share/arduino CACHE PATH "Arduino core and arduino-mk (Debian: arduino-mk, arduino-core-avr)")
if(NOT BALLCHAIN_AVR_GCC OR NOT BALLCHAIN_AVR_SIZE OR NOT BALLCHAIN_MAKE
   OR NOT EXISTS ${BALLCHAIN_ARDUINO_DIR}/Arduino.mk
   OR NOT EXISTS ${BALLCHAIN_ARDUINO_DIR}/hardware/arduino/avr/libraries/Wire)
  message(STATUS "firmware: avr-gcc, avr-size, make or arduino-mk/arduino-core-avr not found "
                 "(apt-get install gcc-avr avr-libc arduino-mk arduino-core-avr); skipping the firmware")
  return()
endif()

set(sketch_dir ${CMAKE_CURRENT_SOURCE_DIR}/ballchain_board)
set(objdir ${CMAKE_CURRENT_BINARY_DIR}/ballchain_board)
set(elf ${objdir}/ballchain_board.elf)
file(GLOB_RECURSE sketch_sources CONFIGURE_DEPENDS
  ${sketch_dir}/*.ino ${sketch_dir}/*.h ${sketch_dir}/*.c ${sketch_dir}/*.cpp)

add_custom_command(
  OUTPUT ${elf}
  COMMAND ${BALLCHAIN_MAKE} -s -C ${sketch_dir} OBJDIR=${objdir}
          ARDUINO_DIR=${BALLCHAIN_ARDUINO_DIR} ARDMK_DIR=${BALLCHAIN_ARDUINO_DIR} AVR_TOOLS_DIR=/usr
          ${objdir}/ballchain_board.hex
  COMMAND ${BALLCHAIN_AVR_SIZE} --mcu=atmega328p -C --format=avr ${elf}
  DEPENDS ${sketch_sources} ${sketch_dir}/Makefile
  WORKING_DIRECTORY ${sketch_dir}
  COMMENT "Building the ATmega328P firmware with arduino-mk"
  VERBATIM)
add_custom_target(ballchain_firmware ALL DEPENDS ${elf})
set(BALLCHAIN_FIRMWARE_ELF ${elf} CACHE INTERNAL "Firmware ELF for simavr")

# The size budget test (flash <= 75% of 32 KB, static RAM <= 75% of 2 KB) is
# registered in test/sim/CMakeLists.txt, after enable_testing().
