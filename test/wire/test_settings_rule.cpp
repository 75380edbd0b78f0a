// SPDX-License-Identifier: BSD-3-Clause
// The setup file's settings rule (ballchain::core, which does not link the
// wire library) and the wire protocol's ballchain_wire_settings_allowed()
// agree over every combination: a setup that loads is one the board accepts,
// and the other way round.
#include <gtest/gtest.h>

#include <cstdint>

#include "ballchain/setup.hpp"
#include "ballchain/wire.h"

namespace {

TEST(SettingsRule, SetupAndWireAgreeOverEveryCombination) {
  int allowed = 0;  // by the setup rule, against the closed-form count below
  for (int g = 0; g <= 8; ++g) {
    for (int h = 0; h < 16; ++h) {
      for (int rx = 0; rx <= 4; ++rx) {
        for (int ry = 0; ry <= 4; ++ry) {
          for (int rz = 0; rz <= 4; ++rz) {
            for (int osr = 0; osr <= 4; ++osr) {
              for (int df = 0; df <= 8; ++df) {
                const ballchain::SensorSettings setup{g, h, {rx, ry, rz}, osr, df};
                const ballchain_wire_settings_t wire{0, static_cast<std::uint8_t>(g), static_cast<std::uint8_t>(h),
                                                     static_cast<std::uint8_t>(rx), static_cast<std::uint8_t>(ry),
                                                     static_cast<std::uint8_t>(rz), static_cast<std::uint8_t>(osr),
                                                     static_cast<std::uint8_t>(df)};
                const bool by_setup = ballchain::sensor_settings_allowed(setup);
                ASSERT_EQ(by_setup, ballchain_wire_settings_allowed(&wire) != 0)
                    << "GAIN_SEL " << g << " HALLCONF " << h << " RES " << rx << ry << rz << " OSR " << osr
                    << " DIG_FILT " << df << ": setup says '" << ballchain::sensor_settings_problem(setup) << "'";
                allowed += by_setup;
              }
            }
          }
        }
      }
    }
  }
  EXPECT_EQ(allowed, 8 * 64 * 29);
}

}  // namespace
