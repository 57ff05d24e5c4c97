// Runs the `presentpostures kinect` command on the real recordings and on
// broken copies of them, checking outputs and exit codes.

#include <sys/wait.h>

#include <unistd.h>
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;

const std::string data_dir = PRESENTPOSTURES_TEST_DATA_DIR;
const std::string keraal = data_dir + "/keraal_G3_kinect_ELK_P1T1.txt";
const std::string laban = data_dir + "/laban_kinect_drawlines.csv";

fs::path scratch() {
  static const fs::path dir = [] {
    const fs::path path = fs::temp_directory_path() / ("pp_cmd_kinect_" + std::to_string(::getpid()));
    fs::create_directories(path);
    return path;
  }();
  return dir;
}

struct Run {
  int status = -1;
  std::string out, err;
};

std::string slurp(const fs::path& path) {
  std::ifstream file(path);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

Run run(const std::string& args) {
  const fs::path out = scratch() / "stdout.txt", err = scratch() / "stderr.txt";
  const std::string command = std::string("'") + PRESENTPOSTURES_CLI + "' kinect " + args + " >'" +
                              out.string() + "' 2>'" + err.string() + "'";
  const int raw = std::system(command.c_str());
  Run result;
  result.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  result.out = slurp(out);
  result.err = slurp(err);
  return result;
}

std::vector<std::vector<std::string>> csv_rows(const fs::path& path) {
  std::ifstream file(path);
  std::vector<std::vector<std::string>> rows;
  for (std::string line; std::getline(file, line);) {
    std::vector<std::string> fields;
    std::stringstream stream(line);
    for (std::string field; std::getline(stream, field, ',');) fields.push_back(field);
    rows.push_back(fields);
  }
  return rows;
}

fs::path broken_copy(const std::string& source, std::size_t line_index, const std::string& replacement) {
  std::ifstream in(source);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  lines.at(line_index) = replacement;
  const fs::path path =
      scratch() / ("broken_" + std::to_string(line_index) + fs::path(source).extension().string());
  std::ofstream out(path);
  for (const auto& line : lines) out << line << '\n';
  return path;
}

}  // namespace

TEST_CASE("kinect KERAAL: trace with forward kinematics, BVH, summary") {
  const fs::path trace = scratch() / "keraal_wrist.csv", bvh = scratch() / "keraal.bvh";
  const Run r = run("'" + keraal + "' --format keraal --trace WristLeft -o '" + trace.string() + "' --bvh '" +
                    bvh.string() + "'");
  INFO(r.err);
  REQUIRE(r.status == 0);
  CHECK_THAT(r.out, Catch::Contains("\"frames\": 193") && Catch::Contains("\"has_orientations\": true"));
  const auto rows = csv_rows(trace);
  REQUIRE(rows.size() == 194);
  CHECK(rows[0] == std::vector<std::string>{"t_ms", "state", "reported_x", "reported_y", "reported_z", "fk_x",
                                            "fk_y", "fk_z"});
  CHECK(rows[1][0] == "0.0000");
  CHECK(rows[2][0] == "33.3333");
  CHECK(rows[193][0] == "6400.0000");
  std::vector<double> errors;
  for (std::size_t i = 1; i < rows.size(); ++i) {
    REQUIRE(rows[i].size() == 8);
    CHECK(rows[i][1] == "2");
    double error = 0;
    for (std::size_t c = 0; c < 3; ++c)
      error += std::pow(std::stod(rows[i][2 + c]) - std::stod(rows[i][5 + c]), 2);
    errors.push_back(std::sqrt(error));
  }
  std::sort(errors.begin(), errors.end());
  CHECK(errors[errors.size() / 2] < 0.015);  // as in test_skeleton: measured 11.8 mm
  const std::string motion = slurp(bvh);
  CHECK(motion.rfind("HIERARCHY\nROOT SpineBase\n", 0) == 0);
  CHECK_THAT(motion, Catch::Contains("MOTION\nFrames: 193\nFrame Time: 0.033333333\n"));

  // --rate-hz changes the time axis of files without timestamps.
  REQUIRE(run("'" + keraal + "' --format keraal --rate-hz 15 --trace WristLeft -o '" + trace.string() + "'")
              .status == 0);
  CHECK(csv_rows(trace)[2][0] == "66.6667");
}

TEST_CASE("kinect Labanotation: states and ticks in the trace, fk nan without orientations") {
  const fs::path trace = scratch() / "laban_wrist.csv";
  const Run r = run("'" + laban + "' --format laban --trace WristRight -o '" + trace.string() + "'");
  INFO(r.err);
  REQUIRE(r.status == 0);
  CHECK_THAT(r.out, Catch::Contains("\"inferred\": 17") && Catch::Contains("\"tracked\": 5308"));
  const auto rows = csv_rows(trace);
  REQUIRE(rows.size() == 214);
  std::vector<std::size_t> inferred;
  for (std::size_t i = 1; i < rows.size(); ++i) {
    if (rows[i][1] == "1") inferred.push_back(i);
    CHECK(rows[i][5] == "nan");
    CHECK(rows[i][7] == "nan");
  }
  CHECK(inferred == std::vector<std::size_t>{118});  // the CSV's line 118
  CHECK(rows[2][0] == "34.0717");                    // (93798584815 - 93798244098) ticks of 100 ns
  CHECK(rows[213][0] == "7233.9845");
  CHECK(rows[1][2] == "0.237013");  // as written in the file
  // BVH works without orientations too (derived from positions).
  const fs::path bvh = scratch() / "laban.bvh";
  REQUIRE(run("'" + laban + "' --format laban --bvh '" + bvh.string() + "'").status == 0);
  CHECK_THAT(slurp(bvh), Catch::Contains("Frames: 213\nFrame Time: 0.0329995"));
}

TEST_CASE("kinect: malformed files and bad options exit 2 naming file, line and problem") {
  const fs::path bad_state = broken_copy(laban, 4, "93798584815,0.1,0.2,0.3,7");
  Run r = run("'" + bad_state.string() + "' --format laban");
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Catch::Contains(bad_state.string() + ":5: expected 101 fields"));
  CHECK(r.out.empty());

  std::ifstream in(keraal);
  std::string first;
  std::getline(in, first);
  const fs::path bad_number =
      broken_copy(keraal, 2, "1.0 oops" + first.substr(first.find(' ', first.find(' ') + 1)));
  r = run("'" + bad_number.string() + "' --format keraal");
  CHECK(r.status == 2);
  CHECK_THAT(r.err,
             Catch::Contains(bad_number.string() + ":3:2: not a finite number for SpineBase.y: 'oops'"));

  r = run("'" + keraal + "' --format laban");  // wrong format: spaces, not commas
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Catch::Contains(keraal + ":1: expected 101 fields"));

  r = run("'" + data_dir + "/no_such_file.txt' --format keraal");
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Catch::Contains("no_such_file.txt: cannot open file"));

  const std::string out = (scratch() / "unused.csv").string();
  r = run("'" + keraal + "' --format keraal --trace WristMiddle -o '" + out + "'");
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Catch::Contains("unknown joint 'WristMiddle'"));
  r = run("'" + keraal + "' --format keraal --trace WristLeft --anchor ShoulderRight -o '" + out + "'");
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Catch::Contains("--anchor ShoulderRight is not above WristLeft"));
  r = run("'" + keraal + "' --format keraal --trace KneeLeft -o '" + out + "'");
  CHECK(r.status == 2);
  CHECK_THAT(r.err, Catch::Contains("pass --anchor"));
  CHECK(run("'" + keraal + "' --format keraal --trace KneeLeft --anchor HipLeft -o '" + out + "'").status ==
        0);
  CHECK(run("'" + keraal + "' --format keraal --trace WristLeft").status == 2);  // -o missing
  CHECK(run("'" + keraal + "' --format xyz").status == 2);
  CHECK(run("'" + keraal + "' --format keraal --rate-hz 0").status == 2);
}
