#include "app_support.hpp"

#include <iostream>

namespace ballchain::app {

const char* version() { return BALLCHAIN_VERSION; }

int parse_command_line(CLI::App& app, int argc, const char* const* argv, const std::string& program,
                       const UsageDescriber& describe) {
  app.set_version_flag("--version", program + " " + version(), "Print \"" + program + " VERSION\" and exit");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --help-all, --version
    const std::string line = describe ? describe(e) : std::string();
    if (!line.empty()) {
      std::cerr << program << ": " << line << "\n";
      return kExitUsage;
    }
    return usage_error(program, e.what());
  }
  return kContinue;
}

int usage_error(const std::string& program, const std::string& message) {
  std::cerr << program << ": " << message << " (see --help)\n";
  return kExitUsage;
}

std::optional<Setup> load_setup(const std::string& program, const std::string& path) {
  try {
    return ballchain::load_setup(path);
  } catch (const SetupError& e) {
    std::cerr << program << ": " << e.what() << "\n";
    return std::nullopt;
  }
}

}  // namespace ballchain::app
