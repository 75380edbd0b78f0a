// Field CSV (docs/design.md section 4): round trip, unlabelled rows, missing
// readings as NaN, and every malformed line reported with file and line.

#include "ballchain/field_csv.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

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

TEST(FieldCsv, RoundTripKeepsEveryBit) {
  std::vector<FieldSample> samples(3);
  samples[0] = {30.0, 90.0, Eigen::Vector3d(1.2345678901234567e-5, -3e-6, 0.1), 0, {}};
  samples[1] = {std::nullopt, std::nullopt, Eigen::Vector3d(1e-7, 2e-7, 3e-7), 0, {}};
  samples[2] = {-180.0, 0.0, Eigen::Vector3d(std::nan(""), 1.0 / 3.0, -0.0), 0, {}};
  const std::string path = ::testing::TempDir() + "/round.csv";
  write_field_csv(path, samples, 1);
  const std::vector<FieldSample> back = read_field_csv(path, 1);
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(*back[0].phi_deg, 30.0);
  EXPECT_EQ(back[0].field_T, samples[0].field_T);
  EXPECT_FALSE(back[1].labelled());
  EXPECT_TRUE(std::isnan(back[2].field_T[0]));
  EXPECT_EQ(back[2].field_T[1], 1.0 / 3.0);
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

TEST(FieldCsv, BadLinesNameFileAndLine) {
  const std::string header = "phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T\n";
  expect_csv_error(header + "0,0,1,2,3\n0,0,1,2\n", "line 3: expected 5 columns, got 4");
  expect_csv_error(header + "0,0,1,abc,3\n", "line 2: column s0_y_T: not a number: 'abc'");
  expect_csv_error(header + "0,0,1,2,3,4\n", "line 2: expected 5 columns, got 6");
  expect_csv_error(header + "0,,1,2,3\n", "line 2: give both phi_deg and psi_deg, or neither");
  expect_csv_error(header + "0,0,1,,3\n", "line 2: column s0_y_T: not a number: ''");
  expect_csv_error("phi_deg,psi_deg,s1_x_T,s0_y_T,s0_z_T\n",
                   "line 1: header does not match the setup's 1 sensors: expected 'phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T' (optionally with a first column t_s)");
  expect_csv_error("", "no header line (expected 'phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T')");
  EXPECT_THROW(read_field_csv("/no/such/file.csv", 1), FieldCsvError);
}

}  // namespace
}  // namespace ballchain
