# Headless build of the sketch with Debian's arduino-mk (DESIGN.md section 5).
#   make -C firmware/ballchain_board OBJDIR=/tmp/ballchain_fw
# CMake's target ballchain_firmware runs this with OBJDIR in the build tree.
# The Arduino IDE ignores this file and builds the same sources.
ARDUINO_DIR   ?= /usr/share/arduino
ARDMK_DIR     ?= /usr/share/arduino
AVR_TOOLS_DIR ?= /usr
BOARD_TAG      = uno
ARDUINO_LIBS   =
OBJDIR        ?= build-$(BOARD_TAG)
TARGET         = ballchain_board

# The sketch's src/ folder, as the Arduino IDE compiles it (recursively).
LOCAL_C_SRCS   = $(wildcard src/*/*.c)
LOCAL_CPP_SRCS = $(wildcard src/*/*.cpp)

CFLAGS_STD    = -std=gnu99
CXXFLAGS_STD  = -std=gnu++11
CXXFLAGS     += -DDECIMAL_DIG=__DECIMAL_DIG__ -Wall -Wextra
CFLAGS       += -Wall -Wextra

include $(ARDMK_DIR)/Arduino.mk

# The Arduino core and the Wire library are third-party: -w for their
# objects only (Debian's core warns about prog_char, new.cpp's unused `tag`
# and an empty declaration in twi.c). The sketch and src/ keep -Wall -Wextra.
$(OBJDIR)/core/%.o: CPPFLAGS += -w
$(OBJDIR)/libs/%.o: CPPFLAGS += -w
$(OBJDIR)/platformlibs/%.o: CPPFLAGS += -w
