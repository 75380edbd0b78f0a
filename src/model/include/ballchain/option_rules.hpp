// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The one wording rule of every options struct's IsValid() (Ceres'
// Solver::Options::IsValid style): the first option out of range, as
//   "PREFIX.KEY: must be RULE, got VALUE"
// (a NaN is in no range). EstimatorOptions, FilterOptions, the calibration's,
// the analyses' and the server's options all say it this way.

#include <sstream>
#include <string>

namespace ballchain {

class OptionRules {
 public:
  explicit OptionRules(const char* prefix) : prefix_(prefix) {}

  /// Records "KEY: must be RULE, got VALUE" unless ok (only the first breach counts).
  template <typename Value>
  OptionRules& require(bool ok, const char* key, const std::string& rule, const Value& value) {
    if (!why_.empty() || ok) return *this;
    std::ostringstream s;
    s << prefix_ << '.' << key << ": must be " << rule << ", got " << value;
    why_ = s.str();
    return *this;
  }
  OptionRules& positive(const char* key, double value) { return require(value > 0.0, key, "positive", value); }
  OptionRules& at_least(const char* key, double value, double minimum) {
    std::ostringstream rule;
    rule << "at least " << minimum;
    return require(value >= minimum, key, rule.str(), value);
  }

  /// True when nothing was out of range; otherwise false, and *error (when
  /// given) says what.
  bool ok(std::string* error) const {
    if (error != nullptr) *error = why_;
    return why_.empty();
  }

 private:
  const char* prefix_;
  std::string why_;
};

}  // namespace ballchain
