// SPDX-License-Identifier: BSD-3-Clause
// Setup files: strict YAML reading (every problem is one line naming the file
// and the field), validation of the physical invariants, and writing.

#include "ballchain/setup.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <utility>

#include "ballchain/any_estimator.hpp"
#include "ballchain/atomic_file.hpp"
#include "ballchain/channel_noise.hpp"
#include "ballchain/constants.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/field_model.hpp"

namespace ballchain {

double sphere_moment_Am2(double remanence_T, double diameter_m) {
  const double volume_m3 = kPi * diameter_m * diameter_m * diameter_m / 6.0;
  return remanence_T * volume_m3 / kMu0;
}

RigModel rig_model(const Setup& setup) {
  RigModel rig;
  rig.chain = setup.chain;
  rig.world_T_base = setup.world_T_base;
  rig.shape_model = setup.shape_model;
  rig.region_gains = setup.region_gains;
  rig.estimator = setup.estimator;
  const Eigen::VectorXd sigma = channel_sigma_T(setup);
  rig.sensors.resize(setup.sensors.size());
  for (int j = 0; j < setup.num_sensors(); ++j) {
    const SensorSpec& in = setup.sensors[j];
    SensorModel& out = rig.sensors[j];
    out.world_p_sensor_m = in.world_p_sensor_m;
    out.world_R_sensor = in.world_R_sensor;
    out.offset_T = in.offset_T;
    out.range_T = in.range_T;
    out.sigma_T = sigma.segment<3>(3 * j);
  }
  return rig;
}

int SensorSettings::period_us() const { return mlx90393_measurement_time_us(osr, dig_filt); }

std::string sensor_settings_problem(const SensorSettings& s) {
  auto range = [](const char* name, int v, int hi) {
    return std::string(name) + " must be 0.." + std::to_string(hi) + ", got " + std::to_string(v);
  };
  if (s.gain_sel < 0 || s.gain_sel > 7) return range("GAIN_SEL", s.gain_sel, 7);
  if (s.hallconf != 0xC) return "HALLCONF must be 0xC (the only one with a datasheet sensitivity table)";
  const char* const res_name[3] = {"RES_X", "RES_Y", "RES_Z"};
  for (int a = 0; a < 3; ++a) {
    if (s.res[a] < 0 || s.res[a] > 3) return range(res_name[a], s.res[a], 3);
  }
  if (s.osr < 0 || s.osr > 3) return range("OSR", s.osr, 3);
  if (s.dig_filt < 0 || s.dig_filt > 7) return range("DIG_FILT", s.dig_filt, 7);
  if (!mlx90393_allowed_at_hallconf_0xC(s.osr, s.dig_filt)) {
    return "OSR " + std::to_string(s.osr) + " with DIG_FILT " + std::to_string(s.dig_filt) +
           " is not allowed at HALLCONF 0xC (MLX90393 datasheet: OSR 0 needs DIG_FILT >= 2, OSR 1 needs "
           "DIG_FILT >= 1)";
  }
  return "";
}

namespace {

// A value from the file as it goes into an error line: control characters
// escaped (a quoted YAML scalar may hold a newline) and long values cut, so
// the error stays one readable line.
std::string printable(const std::string& value, std::size_t kMax = 60) {
  std::string out;
  for (std::size_t i = 0; i < value.size() && i < kMax; ++i) {
    const unsigned char c = static_cast<unsigned char>(value[i]);
    if (c == '\n') {
      out += "\\n";
    } else if (c < 0x20 || c == 0x7F) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02X", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
    }
  }
  if (value.size() > kMax) out += "...";
  return out;
}

// Reads YAML nodes with the dotted path of each field, so every error names
// exactly where it is: "file.yaml: sensors[2].position_m[1]: ...".
class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw SetupError(source_ + ": " + field + ": " + what);
  }

  void expect_map(const YAML::Node& node, const std::string& field, const std::set<std::string>& allowed) const {
    if (!node.IsMap()) fail(field.empty() ? "(top level)" : field, "expected a mapping");
    for (const auto& kv : node) {
      // `? [a, b]: 3` makes a key that is a list: as<std::string>() would throw.
      if (!kv.first.IsScalar()) {
        fail(field.empty() ? "(top level)" : field,
             "a key that is not a plain name (line " + std::to_string(kv.first.Mark().line + 1) + ")");
      }
      const std::string key = kv.first.Scalar();
      if (allowed.count(key) == 0) fail(join(field, printable(key)), "unknown key (allowed: " + list(allowed) + ")");
    }
  }

  YAML::Node required(const YAML::Node& map, const std::string& field, const std::string& key) const {
    const YAML::Node child = map[key];
    if (!child) fail(join(field, key), "missing");
    return child;
  }

  double number(const YAML::Node& node, const std::string& field) const {
    if (!node.IsScalar()) fail(field, "expected a number");
    double value = 0.0;
    if (!YAML::convert<double>::decode(node, value)) fail(field, "expected a number, got '" + printable(node.Scalar()) + "'");
    if (!std::isfinite(value)) fail(field, "not a finite number ('" + printable(node.Scalar()) + "')");
    return value;
  }

  int integer(const YAML::Node& node, const std::string& field) const {
    if (!node.IsScalar()) fail(field, "expected an integer");
    int value = 0;
    if (!YAML::convert<int>::decode(node, value)) fail(field, "expected an integer, got '" + printable(node.Scalar()) + "'");
    return value;
  }

  std::string text(const YAML::Node& node, const std::string& field) const {
    if (!node.IsScalar()) fail(field, "expected a string");
    return node.Scalar();
  }

  Eigen::VectorXd vector(const YAML::Node& node, const std::string& field, int size) const {
    if (!node.IsSequence()) fail(field, "expected a list of numbers");
    if (size >= 0 && static_cast<int>(node.size()) != size) {
      fail(field, "expected " + std::to_string(size) + " numbers, got " + std::to_string(node.size()));
    }
    Eigen::VectorXd v(node.size());
    for (std::size_t i = 0; i < node.size(); ++i) v[i] = number(node[i], field + "[" + std::to_string(i) + "]");
    return v;
  }

  Eigen::Vector3d vector3(const YAML::Node& node, const std::string& field) const { return vector(node, field, 3); }

  /// A rotation as three rows.
  Eigen::Matrix3d rotation(const YAML::Node& node, const std::string& field) const {
    if (!node.IsSequence() || node.size() != 3) fail(field, "expected 3 rows of 3 numbers");
    Eigen::Matrix3d R;
    for (int i = 0; i < 3; ++i) R.row(i) = vector3(node[i], field + "[" + std::to_string(i) + "]").transpose();
    return R;
  }

  static std::string join(const std::string& field, const std::string& key) {
    return field.empty() ? key : field + "." + key;
  }

 private:
  static std::string list(const std::set<std::string>& keys) {
    std::string out;
    for (const auto& k : keys) out += (out.empty() ? "" : ", ") + k;
    return out;
  }
  std::string source_;
};

// Estimator options: one table, used for reading and for writing.
struct IntOption {
  const char* key;
  int EstimatorOptions::*member;
};
struct DoubleOption {
  const char* key;
  double EstimatorOptions::*member;
};
constexpr IntOption kIntOptions[] = {
    {"max_iterations", &EstimatorOptions::max_iterations},
    {"grid_rings", &EstimatorOptions::grid_rings},
    {"grid_outer_points", &EstimatorOptions::grid_outer_points},
    {"cold_start_candidates", &EstimatorOptions::cold_start_candidates},
    {"reweighting_passes", &EstimatorOptions::reweighting_passes},
};
constexpr DoubleOption kDoubleOptions[] = {
    {"gradient_tolerance", &EstimatorOptions::gradient_tolerance},
    {"parameter_tolerance", &EstimatorOptions::parameter_tolerance},
    {"function_tolerance", &EstimatorOptions::function_tolerance},
    {"lost_track_cost_ratio", &EstimatorOptions::lost_track_cost_ratio},
    {"track_noise_floor_T", &EstimatorOptions::track_noise_floor_T},
    {"noise_T", &EstimatorOptions::noise_T},
    {"ambiguity_cost_ratio", &EstimatorOptions::ambiguity_cost_ratio},
    {"ambiguity_tip_distance_m", &EstimatorOptions::ambiguity_tip_distance_m},
};

EstimatorOptions read_estimator(const Reader& in, const YAML::Node& node) {
  std::set<std::string> allowed;
  for (const auto& o : kIntOptions) allowed.insert(o.key);
  for (const auto& o : kDoubleOptions) allowed.insert(o.key);
  in.expect_map(node, "estimator", allowed);
  EstimatorOptions options;
  for (const auto& o : kIntOptions) {
    if (node[o.key]) options.*o.member = in.integer(node[o.key], std::string("estimator.") + o.key);
  }
  for (const auto& o : kDoubleOptions) {
    if (node[o.key]) options.*o.member = in.number(node[o.key], std::string("estimator.") + o.key);
  }
  return options;
}

ChainSpec read_chain(const Reader& in, const YAML::Node& node) {
  in.expect_map(node, "chain", {"num_balls", "ball_diameter_m", "remanence_T", "moment_Am2"});
  ChainSpec chain;
  chain.num_balls = in.integer(in.required(node, "chain", "num_balls"), "chain.num_balls");
  if (chain.num_balls < 1) in.fail("chain.num_balls", "must be at least 1, got " + std::to_string(chain.num_balls));
  // Checked here, before the moments are allocated (2147483647 balls would not fit).
  if (chain.num_balls > kMaxBalls) {
    in.fail("chain.num_balls", "at most " + std::to_string(kMaxBalls) + " balls are supported, got " +
                                   std::to_string(chain.num_balls));
  }
  chain.ball_diameter_m = in.number(in.required(node, "chain", "ball_diameter_m"), "chain.ball_diameter_m");
  const bool has_remanence = static_cast<bool>(node["remanence_T"]);
  const bool has_moment = static_cast<bool>(node["moment_Am2"]);
  if (has_remanence == has_moment) in.fail("chain", "give exactly one of remanence_T or moment_Am2");
  if (has_remanence) {
    const double remanence_T = in.number(node["remanence_T"], "chain.remanence_T");
    chain.moment_Am2.assign(chain.num_balls, sphere_moment_Am2(remanence_T, chain.ball_diameter_m));
  } else if (node["moment_Am2"].IsScalar()) {
    chain.moment_Am2.assign(chain.num_balls, in.number(node["moment_Am2"], "chain.moment_Am2"));
  } else {
    const Eigen::VectorXd mu = in.vector(node["moment_Am2"], "chain.moment_Am2", chain.num_balls);
    chain.moment_Am2.assign(mu.data(), mu.data() + mu.size());
  }
  return chain;
}

// A `settings:` map (top level or per sensor) applied over `base`: only the
// keys it names change. HALLCONF is not a key: it is fixed at 0xC.
SensorSettings read_settings(const Reader& in, const YAML::Node& node, const std::string& field,
                             SensorSettings base) {
  if (node.IsMap() && node["hallconf"]) {
    in.fail(field + ".hallconf", "HALLCONF is fixed at 0xC (the only one with a datasheet sensitivity table); "
                                 "remove the key");
  }
  in.expect_map(node, field, {"gain_sel", "res", "osr", "dig_filt"});
  auto bounded = [&](const char* key, int hi) {
    const std::string f = field + "." + key;
    const int v = in.integer(node[key], f);
    if (v < 0 || v > hi) in.fail(f, "must be 0.." + std::to_string(hi) + ", got " + std::to_string(v));
    return v;
  };
  if (node["gain_sel"]) base.gain_sel = bounded("gain_sel", 7);
  if (node["osr"]) base.osr = bounded("osr", 3);
  if (node["dig_filt"]) base.dig_filt = bounded("dig_filt", 7);
  if (node["res"]) {
    const YAML::Node res = node["res"];
    const std::string f = field + ".res";
    if (res.IsSequence()) {
      if (res.size() != 3) in.fail(f, "expected one integer or 3 ([x, y, z]), got " + std::to_string(res.size()));
      for (std::size_t a = 0; a < 3; ++a) {
        const std::string fa = f + "[" + std::to_string(a) + "]";
        const int v = in.integer(res[a], fa);
        if (v < 0 || v > 3) in.fail(fa, "must be 0..3, got " + std::to_string(v));
        base.res[a] = v;
      }
    } else {
      if (!res.IsScalar()) in.fail(f, "expected an integer 0..3 or [x, y, z]");
      const int v = in.integer(res, f);
      if (v < 0 || v > 3) in.fail(f, "must be 0..3, got " + std::to_string(v));
      base.res = {v, v, v};
    }
  }
  return base;
}

// A sensor's name becomes a ROS topic (/ballchain/NAME/field), a frame id
// and a CSV/JSON key: letters, digits, '_' and '-' only, 1 to 32 of them.
std::string sensor_name_problem(const std::string& name) {
  constexpr std::size_t kMaxLength = 32;
  if (name.empty()) return "empty sensor name";
  if (name.size() > kMaxLength) return "sensor name longer than " + std::to_string(kMaxLength) + " characters";
  for (const char c : name) {
    const bool allowed = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    if (!allowed) {
      return "sensor name '" + printable(name) + "' may hold letters, digits, '_' and '-' only (it names ROS topics "
             "and frames)";
    }
  }
  return {};
}

SensorSpec read_sensor(const Reader& in, const YAML::Node& node, const std::string& field,
                       const std::optional<SensorSettings>& common) {
  in.expect_map(node, field,
                {"name", "i2c_address", "position_m", "rotation", "offset_T", "range_T", "noise_T", "settings"});
  SensorSpec s;
  s.name = in.text(in.required(node, field, "name"), field + ".name");
  s.i2c_address = in.integer(in.required(node, field, "i2c_address"), field + ".i2c_address");
  s.world_p_sensor_m = in.vector3(in.required(node, field, "position_m"), field + ".position_m");
  s.world_R_sensor = in.rotation(in.required(node, field, "rotation"), field + ".rotation");
  if (node["offset_T"]) s.offset_T = in.vector3(node["offset_T"], field + ".offset_T");
  if (node["range_T"]) s.range_T = in.number(node["range_T"], field + ".range_T");
  if (node["noise_T"]) s.noise_T = in.vector3(node["noise_T"], field + ".noise_T");
  s.settings = common;
  if (node["settings"]) {
    s.settings = read_settings(in, node["settings"], field + ".settings", common.value_or(SensorSettings{}));
  }
  if (s.settings) {
    const std::string problem = sensor_settings_problem(*s.settings);
    if (!problem.empty()) in.fail(node["settings"] ? field + ".settings" : "settings", problem);
  }
  return s;
}

void check_rotation(const Reader& in, const Eigen::Matrix3d& R, const std::string& field) {
  const double error = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (error > 1e-6) in.fail(field, "not orthonormal (max |R^T R - I| = " + std::to_string(error) + ")");
  if (R.determinant() < 0.0) in.fail(field, "is a reflection (determinant -1), not a rotation");
}

std::string degrees(double rad) {
  std::ostringstream s;
  s << std::lround(rad * kDegPerRad);
  return s.str();
}

}  // namespace

void validate_setup(const Setup& setup, const std::string& source) {
  const Reader in(source);
  const ChainSpec& chain = setup.chain;
  if (chain.num_balls < 1) in.fail("chain.num_balls", "must be at least 1, got " + std::to_string(chain.num_balls));
  if (chain.num_balls > kMaxBalls) {
    in.fail("chain.num_balls", "at most " + std::to_string(kMaxBalls) + " balls are supported, got " +
                                   std::to_string(chain.num_balls));
  }
  if (!(chain.ball_diameter_m > 0.0)) in.fail("chain.ball_diameter_m", "must be positive");
  if (static_cast<int>(chain.moment_Am2.size()) != chain.num_balls) {
    in.fail("chain.moment_Am2", "expected " + std::to_string(chain.num_balls) + " moments, got " +
                                    std::to_string(chain.moment_Am2.size()));
  }
  for (std::size_t k = 0; k < chain.moment_Am2.size(); ++k) {
    if (!(std::isfinite(chain.moment_Am2[k]) && chain.moment_Am2[k] > 0.0)) {
      in.fail("chain.moment_Am2[" + std::to_string(k) + "]", "must be a positive finite number");
    }
  }
  check_rotation(in, setup.world_T_base.linear(), "world_T_base.rotation");
  if (!setup.world_T_base.matrix().allFinite()) in.fail("world_T_base", "not finite");
  if (setup.sensors.empty()) in.fail("sensors", "at least one sensor is needed");
  std::set<std::string> names;
  std::set<int> addresses;
  for (int j = 0; j < setup.num_sensors(); ++j) {
    const SensorSpec& s = setup.sensors[j];
    const std::string field = "sensors[" + std::to_string(j) + "]";
    const std::string name_problem = sensor_name_problem(s.name);
    if (!name_problem.empty()) in.fail(field + ".name", name_problem);
    if (!names.insert(s.name).second) in.fail(field + ".name", "duplicate sensor name '" + printable(s.name) + "'");
    if (s.i2c_address < 0 || s.i2c_address > 0x7F) in.fail(field + ".i2c_address", "not a 7-bit I2C address");
    if (!addresses.insert(s.i2c_address).second) in.fail(field + ".i2c_address", "duplicate I2C address");
    check_rotation(in, s.world_R_sensor, field + ".rotation");
    if (!s.world_p_sensor_m.allFinite()) in.fail(field + ".position_m", "not finite");
    if (!s.offset_T.allFinite()) in.fail(field + ".offset_T", "not finite");
    if (!(s.range_T > 0.0)) in.fail(field + ".range_T", "must be positive");
    if (s.noise_T) {
      for (int a = 0; a < 3; ++a) {
        const double v = (*s.noise_T)[a];
        if (!(std::isfinite(v) && v > 0.0)) {
          std::ostringstream m;
          m << "must be a positive finite RMS noise in tesla, got " << v;
          in.fail(field + ".noise_T[" + std::to_string(a) + "]", m.str());
        }
        if (!(v < s.range_T)) {
          std::ostringstream m;
          m << "must be below the sensor's range_T (" << s.range_T << " T), got " << v;
          in.fail(field + ".noise_T[" + std::to_string(a) + "]", m.str());
        }
      }
    }
    if (s.settings) {
      const std::string problem = sensor_settings_problem(*s.settings);
      if (!problem.empty()) in.fail(field + ".settings", problem);
    }
  }
  // The dipole model is singular at a ball centre and meaningless inside a
  // ball: no sensor may be within a ball for any shape of the workspace.
  const CcFieldModel model(rig_model(setup));
  const double radius_m = 0.5 * chain.ball_diameter_m;
  for (int i_psi = 0; i_psi <= 12; ++i_psi) {
    for (int i_phi = 0; i_phi < (i_psi == 0 ? 1 : 24); ++i_phi) {
      const double phi = i_phi * kPi / 12.0;
      const double psi = i_psi * kPi / 12.0;
      const Eigen::Matrix3Xd balls = model.ball_positions_m(gamma_from_phi_psi(phi, psi));
      for (int j = 0; j < setup.num_sensors(); ++j) {
        for (int k = 0; k < balls.cols(); ++k) {
          if ((balls.col(k) - setup.sensors[j].world_p_sensor_m).norm() <= radius_m) {
            in.fail("sensors[" + std::to_string(j) + "].position_m",
                    "inside ball " + std::to_string(k + 1) + " of the chain at phi " + degrees(phi) + " deg, psi " +
                        degrees(psi) + " deg");
          }
        }
      }
    }
  }
  std::string why;
  if (!setup.estimator.IsValid(&why)) throw SetupError(source + ": " + why);
  for (std::size_t r = 0; r < setup.region_gains.size(); ++r) {
    const RegionGain& g = setup.region_gains[r];
    const std::string field = "region_gains[" + std::to_string(r) + "]";
    if (g.gain.size() != setup.num_channels()) {
      in.fail(field + ".gain", "expected " + std::to_string(setup.num_channels()) + " gains (3 per sensor), got " +
                                   std::to_string(g.gain.size()));
    }
    if ((g.gain.array() < 0.0).any()) in.fail(field + ".gain", "gains must not be negative");
    if (g.gamma.norm() > kPi + 1e-9) in.fail(field + ".gamma", "|gamma| must not exceed pi");
  }
}

namespace {

// Unique I2C addresses: at most one sensor per 7-bit address.
constexpr std::size_t kMaxSensors = 128;

Setup read_setup(const Reader& in, const YAML::Node& root, const std::string& source);

}  // namespace

Setup parse_setup(const std::string& yaml_text, const std::string& source) {
  const Reader in(source);
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw SetupError(source + ": line " + std::to_string(e.mark.line + 1) + ": not valid YAML: " + printable(e.msg, 200));
  }
  if (!root || root.IsNull()) throw SetupError(source + ": file is empty");
  try {
    return read_setup(in, root, source);
  } catch (const YAML::Exception& e) {
    // The Reader checks every node it converts; this is the net under it, so
    // that no yaml-cpp exception leaves without the file's name.
    throw SetupError(source + ": line " + std::to_string(e.mark.line + 1) + ": " + printable(e.msg, 200));
  }
}

namespace {

Setup read_setup(const Reader& in, const YAML::Node& root, const std::string& source) {
  in.expect_map(root, "",
                {"name", "chain", "shape_model", "world_T_base", "sensors", "settings", "estimator", "region_gains"});
  Setup setup;
  setup.name = root["name"] ? in.text(root["name"], "name") : std::string();
  setup.chain = read_chain(in, in.required(root, "", "chain"));
  if (root["shape_model"]) {
    in.expect_map(root["shape_model"], "shape_model", {"type"});
    setup.shape_model.type = in.text(in.required(root["shape_model"], "shape_model", "type"), "shape_model.type");
    if (const std::string why = unknown_shape_model(setup.shape_model.type); !why.empty()) {
      in.fail("shape_model.type", why);
    }
  }

  const YAML::Node base = in.required(root, "", "world_T_base");
  in.expect_map(base, "world_T_base", {"position_m", "rotation"});
  setup.world_T_base.translation() =
      in.vector3(in.required(base, "world_T_base", "position_m"), "world_T_base.position_m");
  setup.world_T_base.linear() = in.rotation(in.required(base, "world_T_base", "rotation"), "world_T_base.rotation");

  const YAML::Node sensors = in.required(root, "", "sensors");
  if (!sensors.IsSequence()) in.fail("sensors", "expected a list of sensors");
  if (sensors.size() > kMaxSensors) {
    in.fail("sensors", "at most " + std::to_string(kMaxSensors) + " sensors (one per 7-bit I2C address), got " +
                           std::to_string(sensors.size()));
  }
  std::optional<SensorSettings> common;
  if (root["settings"]) common = read_settings(in, root["settings"], "settings", SensorSettings{});
  for (std::size_t j = 0; j < sensors.size(); ++j) {
    setup.sensors.push_back(read_sensor(in, sensors[j], "sensors[" + std::to_string(j) + "]", common));
  }
  if (root["estimator"]) setup.estimator = read_estimator(in, root["estimator"]);
  if (root["region_gains"]) {
    const YAML::Node gains = root["region_gains"];
    if (!gains.IsSequence()) in.fail("region_gains", "expected a list");
    for (std::size_t r = 0; r < gains.size(); ++r) {
      const std::string field = "region_gains[" + std::to_string(r) + "]";
      in.expect_map(gains[r], field, {"gamma", "gain"});
      RegionGain g;
      g.gamma = in.vector(in.required(gains[r], field, "gamma"), field + ".gamma", 2);
      g.gain = in.vector(in.required(gains[r], field, "gain"), field + ".gain", -1);
      setup.region_gains.push_back(g);
    }
  }
  validate_setup(setup, source);
  return setup;
}

}  // namespace

Setup load_setup(const std::string& path) {
  std::string text;
  try {
    text = read_regular_file(path, kMaxSetupFileBytes, "setup file");
  } catch (const FileReadError& e) {
    throw SetupError(e.what());
  }
  return parse_setup(text, path);
}

namespace {
void emit_vector(YAML::Emitter& out, const Eigen::VectorXd& v) {
  out << YAML::Flow << YAML::BeginSeq;
  for (int i = 0; i < v.size(); ++i) out << v[i];
  out << YAML::EndSeq;
}
void emit_rotation(YAML::Emitter& out, const Eigen::Matrix3d& R) {
  out << YAML::BeginSeq;
  for (int i = 0; i < 3; ++i) emit_vector(out, R.row(i).transpose());
  out << YAML::EndSeq;
}
}  // namespace

std::string setup_to_yaml(const Setup& setup) {
  YAML::Emitter out;
  out.SetDoublePrecision(17);
  out << YAML::BeginMap;
  out << YAML::Key << "name" << YAML::Value << setup.name;
  out << YAML::Key << "chain" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "num_balls" << YAML::Value << setup.chain.num_balls;
  out << YAML::Key << "ball_diameter_m" << YAML::Value << setup.chain.ball_diameter_m;
  out << YAML::Key << "moment_Am2" << YAML::Value;
  emit_vector(out, Eigen::Map<const Eigen::VectorXd>(setup.chain.moment_Am2.data(),
                                                     static_cast<Eigen::Index>(setup.chain.moment_Am2.size())));
  out << YAML::EndMap;
  if (setup.shape_model.type != ShapeModelSpec().type) {
    out << YAML::Key << "shape_model" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "type" << YAML::Value << setup.shape_model.type << YAML::EndMap;
  }
  out << YAML::Key << "world_T_base" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "position_m" << YAML::Value;
  emit_vector(out, setup.world_T_base.translation());
  out << YAML::Key << "rotation" << YAML::Value;
  emit_rotation(out, setup.world_T_base.linear());
  out << YAML::EndMap;
  out << YAML::Key << "sensors" << YAML::Value << YAML::BeginSeq;
  for (const SensorSpec& s : setup.sensors) {
    out << YAML::BeginMap;
    out << YAML::Key << "name" << YAML::Value << s.name;
    out << YAML::Key << "i2c_address" << YAML::Value << YAML::Hex << s.i2c_address << YAML::Dec;
    out << YAML::Key << "position_m" << YAML::Value;
    emit_vector(out, s.world_p_sensor_m);
    out << YAML::Key << "rotation" << YAML::Value;
    emit_rotation(out, s.world_R_sensor);
    out << YAML::Key << "offset_T" << YAML::Value;
    emit_vector(out, s.offset_T);
    out << YAML::Key << "range_T" << YAML::Value << s.range_T;
    if (s.noise_T) {
      out << YAML::Key << "noise_T" << YAML::Value;
      emit_vector(out, *s.noise_T);
    }
    if (s.settings) {
      const SensorSettings& c = *s.settings;
      out << YAML::Key << "settings" << YAML::Value << YAML::Flow << YAML::BeginMap;
      out << YAML::Key << "gain_sel" << YAML::Value << c.gain_sel;
      out << YAML::Key << "res" << YAML::Value << YAML::Flow << YAML::BeginSeq << c.res[0] << c.res[1] << c.res[2]
          << YAML::EndSeq;
      out << YAML::Key << "osr" << YAML::Value << c.osr;
      out << YAML::Key << "dig_filt" << YAML::Value << c.dig_filt;
      out << YAML::EndMap;
    }
    out << YAML::EndMap;
  }
  out << YAML::EndSeq;
  out << YAML::Key << "estimator" << YAML::Value << YAML::BeginMap;
  for (const auto& o : kIntOptions) out << YAML::Key << o.key << YAML::Value << setup.estimator.*o.member;
  for (const auto& o : kDoubleOptions) out << YAML::Key << o.key << YAML::Value << setup.estimator.*o.member;
  out << YAML::EndMap;
  if (!setup.region_gains.empty()) {
    out << YAML::Key << "region_gains" << YAML::Value << YAML::BeginSeq;
    for (const RegionGain& g : setup.region_gains) {
      out << YAML::BeginMap << YAML::Key << "gamma" << YAML::Value;
      emit_vector(out, g.gamma);
      out << YAML::Key << "gain" << YAML::Value;
      emit_vector(out, g.gain);
      out << YAML::EndMap;
    }
    out << YAML::EndSeq;
  }
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

void save_setup(const Setup& setup, const std::string& path) {
  try {
    write_file_atomically(path, "# ballchain setup, written by ballchain; see docs/setup.md\n" + setup_to_yaml(setup));
  } catch (const FileWriteError& e) {
    throw SetupError(e.what());
  }
}

}  // namespace ballchain
