// SPDX-License-Identifier: BSD-3-Clause
// Field CSV (docs/design.md section 4): round trip, unlabelled rows, missing
// readings as NaN, and every malformed line reported with file and line.

#include "ballchain/field_csv.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>

#include <cstdio>

#include <algorithm>
#include <iterator>
#include <streambuf>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <sstream>

namespace ballchain {
namespace {

std::string write_text(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "/" + name;
  std::ofstream(path) << text;
  return path;
}

void expect_csv_error(const std::string& text, const std::string& message) {
  // One file per test: ctest runs the tests of this program in parallel.
  const std::string path =
      write_text(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "_bad.csv", text);
  try {
    read_field_csv(path, 1);
    ADD_FAILURE() << "no error, expected: " << message;
  } catch (const FieldCsvError& e) {
    EXPECT_EQ(std::string(e.what()), path + ": " + message);
  }
}

TEST(FieldCsv, HeaderNamesEveryChannel) {
  EXPECT_EQ(field_csv_header(2), "phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T,s1_x_T,s1_y_T,s1_z_T");
}

// The same double, bit for bit (-0.0 is not +0.0 here), or both NaN.
::testing::AssertionResult same_bits(double a, double b) {
  if (std::isnan(a) && std::isnan(b)) return ::testing::AssertionSuccess();
  std::uint64_t ba = 0, bb = 0;
  std::memcpy(&ba, &a, sizeof a);
  std::memcpy(&bb, &b, sizeof b);
  if (ba == bb) return ::testing::AssertionSuccess();
  std::ostringstream message;
  message << std::setprecision(17) << a << " != " << b << " (bit patterns " << std::hex << ba << ", " << bb << ")";
  return ::testing::AssertionFailure() << message.str();
}

TEST(FieldCsv, RoundTripKeepsEveryBit) {
  std::vector<FieldSample> samples(3);
  samples[0] = {30.0, 90.0, Eigen::Vector3d(1.2345678901234567e-5, -3e-6, 0.1), 0, {}};
  samples[1] = {std::nullopt, std::nullopt, Eigen::Vector3d(1e-7, 2e-7, 3e-7), 0, {}};
  samples[2] = {-180.0, -0.0, Eigen::Vector3d(std::nan(""), 1.0 / 3.0, -0.0), 0, {}};
  const std::string path = ::testing::TempDir() + "/round.csv";
  write_field_csv(path, samples, 1);
  const std::vector<FieldSample> back = read_field_csv(path, 1);
  ASSERT_EQ(back.size(), 3u);
  for (std::size_t k = 0; k < samples.size(); ++k) {
    ASSERT_EQ(back[k].labelled(), samples[k].labelled()) << "row " << k;
    if (samples[k].labelled()) {
      EXPECT_TRUE(same_bits(*back[k].phi_deg, *samples[k].phi_deg)) << "row " << k << " phi";
      EXPECT_TRUE(same_bits(*back[k].psi_deg, *samples[k].psi_deg)) << "row " << k << " psi";
    }
    ASSERT_EQ(back[k].field_T.size(), 3);
    for (int c = 0; c < 3; ++c) {
      EXPECT_TRUE(same_bits(back[k].field_T[c], samples[k].field_T[c])) << "row " << k << " channel " << c;
    }
  }
  EXPECT_FALSE(back[1].labelled());
  EXPECT_TRUE(std::isnan(back[2].field_T[0]));
  // The negative zeros keep their sign.
  EXPECT_TRUE(std::signbit(back[2].field_T[2]));
  EXPECT_EQ(back[2].field_T[2], 0.0);
  EXPECT_TRUE(std::signbit(*back[2].psi_deg));
}

TEST(FieldCsv, ATimeColumnIsReadWrittenAndMustIncrease) {
  const std::string path = write_text("timed.csv", "t_s,phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n"
                                                   "0.5,10,20,1e-6,2e-6,3e-6\n"
                                                   "0.502,,,4e-6,nan,6e-6\n");
  const std::vector<FieldSample> read = read_field_csv(path, 1);
  ASSERT_EQ(read.size(), 2u);
  EXPECT_EQ(*read[0].t_s, 0.5);
  EXPECT_EQ(*read[0].phi_deg, 10.0);
  EXPECT_EQ(*read[0].psi_deg, 20.0);
  EXPECT_EQ(read[0].field_T[2], 3e-6);
  EXPECT_EQ(*read[1].t_s, 0.502);
  EXPECT_FALSE(read[1].labelled());
  EXPECT_TRUE(std::isnan(read[1].field_T[1]));
  const std::string again = ::testing::TempDir() + "/timed_again.csv";
  write_field_csv(again, read, 1);
  std::ifstream in(again);
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "t_s,phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T");
  EXPECT_EQ(*read_field_csv(again, 1)[1].t_s, 0.502);
  expect_csv_error("t_s,phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n1,,,0,0,0\n1,,,0,0,0\n",
                   "line 3: column t_s: not after the previous row's");
  expect_csv_error("t_s,phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\nnan,,,0,0,0\n", "line 2: column t_s: not finite");
  expect_csv_error("t_s,phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n,,,0,0,0\n", "line 2: column t_s: not a number: ''");
}

TEST(FieldCsv, TheLabelColumnsAreOptional) {
  // A file of t_s and the sensors' columns only (any model's recording).
  const std::string path = write_text("unlabelled.csv", "t_s,s0_x_T,s0_y_T,s0_z_T\n0.5,1e-6,2e-6,3e-6\n0.6,4e-6,5e-6,6e-6\n");
  const std::vector<FieldSample> read = read_field_csv(path, 1);
  ASSERT_EQ(read.size(), 2u);
  EXPECT_EQ(*read[1].t_s, 0.6);
  EXPECT_FALSE(read[0].labelled());
  EXPECT_EQ(read[1].field_T[0], 4e-6);
  EXPECT_EQ(read[1].field_T[2], 6e-6);
  const std::vector<FieldSample> bare = read_field_csv(write_text("bare.csv", "s0_x_T,s0_y_T,s0_z_T\n1e-6,2e-6,3e-6\n"), 1);
  ASSERT_EQ(bare.size(), 1u);
  EXPECT_FALSE(bare[0].t_s.has_value());
  EXPECT_EQ(bare[0].field_T[1], 2e-6);
  expect_csv_error("t_s,s0_x_T,s0_y_T,s0_z_T\n0.5,,1,2\n", "line 2: column s0_x_T: not a number: ''");
}

TEST(FieldCsv, BadLinesNameFileAndLine) {
  const std::string header = "phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n";
  expect_csv_error(header + "0,0,1,2,3\n0,0,1,2\n", "line 3: expected 5 columns, got 4");
  expect_csv_error(header + "0,0,1,abc,3\n", "line 2: column s0_y_T: not a number: 'abc'");
  expect_csv_error(header + "0,0,1,2,3,4\n", "line 2: expected 5 columns, got 6");
  expect_csv_error(header + "0,,1,2,3\n", "line 2: give both phi_deg and psi_deg, or neither");
  expect_csv_error(header + "0,0,1,,3\n", "line 2: column s0_y_T: not a number: ''");
  expect_csv_error("phi_deg,psi_deg,s1_x_T,s0_y_T,s0_z_T\n",
                   "line 1: header does not match the setup's 1 sensors: expected 'phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T' (optionally with a first column t_s, and without phi_deg,psi_deg)");
  expect_csv_error("", "no header line (expected 'phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T')");
  EXPECT_THROW(read_field_csv("/no/such/file.csv", 1), FieldCsvError);
}


// An endless stream of one byte, like stdin from /dev/zero.
class EndlessBuf : public std::streambuf {
 public:
  explicit EndlessBuf(char c) { std::fill(std::begin(chunk_), std::end(chunk_), c); }

 protected:
  int_type underflow() override {
    setg(chunk_, chunk_, chunk_ + sizeof chunk_);
    return traits_type::to_int_type(chunk_[0]);
  }

 private:
  char chunk_[1 << 16];
};

TEST(FieldCsv, OnlyARegularFileIsReadAndAStreamIsBounded) {
  try {
    read_field_csv("/dev/zero", 1);
    ADD_FAILURE() << "read /dev/zero";
  } catch (const FieldCsvError& e) {
    EXPECT_EQ(std::string(e.what()), "/dev/zero: not a regular file (a character device)");
  }
  try {
    read_field_csv(::testing::TempDir(), 1);
    ADD_FAILURE() << "read a folder";
  } catch (const FieldCsvError& e) {
    EXPECT_NE(std::string(e.what()).find(": not a regular file (a folder)"), std::string::npos) << e.what();
  }
  // stdin from /dev/zero: one line without end, refused at the limit (it
  // grew until the allocation failed).
  EndlessBuf zeros('0');
  std::istream in(&zeros);
  try {
    read_field_csv(in, "stdin", 1);
    ADD_FAILURE() << "read without bound";
  } catch (const FieldCsvError& e) {
    EXPECT_EQ(std::string(e.what()),
              "stdin: line 1: more than " + std::to_string(kMaxFieldCsvBytes) + " bytes of field data");
  }
}

TEST(FieldCsv, WritingToADeviceKeepsTheDevice) {
  std::vector<FieldSample> samples(1);
  samples[0].field_T = Eigen::Vector3d(1e-6, 2e-6, 3e-6);
  // Root writes to a null device of its own (a broken build must not
  // destroy /dev/null); anyone else cannot replace /dev/null.
  std::string device = ::testing::TempDir() + "/field_csv_null";
  std::remove(device.c_str());
  if (::mknod(device.c_str(), S_IFCHR | 0666, ::makedev(1, 3)) != 0) device = "/dev/null";
  write_field_csv(device, samples, 1);
  struct stat st {};
  ASSERT_EQ(::lstat(device.c_str(), &st), 0);
  EXPECT_TRUE(S_ISCHR(st.st_mode)) << device;
  if (device != "/dev/null") std::remove(device.c_str());
}

}  // namespace
}  // namespace ballchain
