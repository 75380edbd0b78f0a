# SPDX-License-Identifier: BSD-3-Clause
# Headless build of the sketch with Debian's arduino-mk (firmware/README.md).
#   make -C firmware/ballchain_board OBJDIR=/tmp/ballchain_fw
# CMake's target ballchain_firmware runs this with OBJDIR in the build tree.
# The Arduino IDE ignores this file and builds the same sources.
ARDUINO_DIR   ?= /usr/share/arduino
ARDMK_DIR     ?= /usr/share/arduino
AVR_TOOLS_DIR ?= /usr
BOARD_TAG      = uno
# No library: the TWI driver is src/board/twi_bus.cpp (not Wire).
ARDUINO_LIBS   =
OBJDIR        ?= build-$(BOARD_TAG)
TARGET         = ballchain_board

# The sketch's src/ folder, as the Arduino IDE compiles it (recursively).
LOCAL_C_SRCS   = $(wildcard src/*/*.c)
LOCAL_CPP_SRCS = $(wildcard src/*/*.cpp)

CFLAGS_STD    = -std=gnu99
CXXFLAGS_STD  = -std=gnu++11
CXXFLAGS     += -DDECIMAL_DIG=__DECIMAL_DIG__ -Wall -Wextra
# -MP: a phony target per header in the .d files, so a header that is
# removed or renamed does not break an incremental build.
CPPFLAGS     += -MP
CFLAGS       += -Wall -Wextra

include $(ARDMK_DIR)/Arduino.mk

# The Arduino core is third-party: -w for its
# objects only (Debian's core warns about prog_char, new.cpp's unused `tag`
# and an empty declaration in twi.c). The sketch and src/ keep -Wall -Wextra.
$(OBJDIR)/core/%.o: CPPFLAGS += -w
$(OBJDIR)/libs/%.o: CPPFLAGS += -w
$(OBJDIR)/platformlibs/%.o: CPPFLAGS += -w
