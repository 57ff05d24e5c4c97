// Readers of the real recordings in tests/data (README.md there: sources,
// licences, formats), shared by the tests that use the same files.
#pragma once

#include <catch2/catch.hpp>
#include <fstream>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/quaternion.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace presentpostures::test {

inline std::string data_path(const std::string& name) {
  return std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/" + name;
}

/// A whitespace-separated numeric file (KERAAL), `fields` numbers per line.
inline std::vector<std::vector<double>> read_number_rows(const std::string& name, std::size_t fields) {
  std::ifstream file(data_path(name));
  REQUIRE(file.good());
  std::vector<std::vector<double>> rows;
  std::string line;
  while (std::getline(file, line)) {
    std::istringstream stream(line);
    std::vector<double> row;
    double value = 0;
    while (stream >> value) row.push_back(value);
    REQUIRE(row.size() == fields);
    rows.push_back(row);
  }
  return rows;
}

/// The Android rotation-vector recording: epoch-millisecond times and the
/// quaternions as recorded (w, x, y, z columns; not normalised).
struct AndroidRotationVector {
  std::vector<Nanoseconds> times;
  std::vector<Quaterniond> earth_q_sensor;
};

inline AndroidRotationVector read_android_rotation_vector() {
  std::ifstream file(data_path("android_rotvec_digit0.csv"));
  REQUIRE(file);
  io::CsvReader csv(file, "android_rotvec_digit0.csv");
  csv.read_header();
  const std::size_t t = csv.column("timestamp"), w = csv.column("quaternion_w"),
                    x = csv.column("quaternion_x"), y = csv.column("quaternion_y"),
                    z = csv.column("quaternion_z");
  AndroidRotationVector recording;
  while (csv.next_row()) {
    recording.times.push_back(csv.milliseconds(t));
    recording.earth_q_sensor.push_back(from_wxyz(csv.number(w), csv.number(x), csv.number(y), csv.number(z)));
  }
  return recording;
}

}  // namespace presentpostures::test
