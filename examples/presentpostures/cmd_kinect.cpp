// presentpostures kinect INPUT --format keraal|laban [--rate-hz R]
//                        [--trace JOINT [--anchor JOINT] -o OUT.csv] [--bvh OUT.bvh]
//
// Reads a recorded Kinect v2 body file, picks the presenter (the body
// tracked longest), fits the skeleton's bone lengths to it (median over
// frames with both ends Tracked) and prints a JSON summary on stdout.
// --trace writes one row per frame of the presenter:
//   t_ms,state,reported_x,reported_y,reported_z,fk_x,fk_y,fk_z
// t_ms from the first frame (file ticks, or frame index / --rate-hz), the
// joint's tracking state (0, 1, 2), its reported position, and its position
// by forward kinematics from the Kinect orientations and the estimated bone
// lengths, anchored at the reported position of --anchor (default: the
// joint's shoulder). fk is nan where the file has no orientations or a
// chain bone's orientation is missing (leaf joints report none).
// --bvh writes the whole body, one BVH frame per input frame, at the
// nominal rate (KERAAL: 1 / --rate-hz; files with ticks: the median frame
// interval, since BVH has one fixed frame time).

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <presentpostures/skeleton.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "output.hpp"

namespace presentpostures::cli {
namespace {

namespace k2 = kinect_v2;

struct KinectOptions {
  std::string input;
  std::string format;
  double rate_hz = 30.0;
  std::string trace;
  std::string anchor;
  std::string output;
  std::string bvh;
};

InputError option_error(const std::string& problem) {
  return InputError({"command line", std::nullopt, std::nullopt, std::nullopt}, problem);
}

k2::JointType joint_option(const std::string& text, const std::string& option) {
  const auto joint = k2::joint_from_name(text);
  if (!joint)
    throw option_error(option + ": unknown joint '" + text +
                       "' (use the SDK's JointType names, e.g. WristRight)");
  return *joint;
}

std::string format_number(double value, const char* format) {
  char buffer[48];
  std::snprintf(buffer, sizeof buffer, format, value);
  return buffer;
}

void write_trace(const KinectOptions& options, const io::KinectRecording& recording,
                 const k2::BodyStream& stream, const Skeletond& skeleton) {
  const k2::JointType joint = joint_option(options.trace, "--trace");
  k2::JointType anchor{};
  if (!options.anchor.empty()) {
    anchor = joint_option(options.anchor, "--anchor");
  } else {
    const auto side = k2::side_of(joint);
    if (!side || !skeleton.is_ancestor(k2::index(k2::shoulder(*side)), k2::index(joint)))
      throw option_error("--trace " + options.trace + " has no shoulder above it; pass --anchor");
    anchor = k2::shoulder(*side);
  }
  if (!skeleton.is_ancestor(k2::index(anchor), k2::index(joint)))
    throw option_error("--anchor " + std::string(k2::name(anchor)) + " is not above " + k2::name(joint) +
                       " in the skeleton");
  const std::vector<std::size_t> chain = skeleton.chain(k2::index(anchor), k2::index(joint));

  std::ostringstream out;
  out << "t_ms,state,reported_x,reported_y,reported_z,fk_x,fk_y,fk_z\n";
  const Nanoseconds first = k2::frame_time(recording.frames.front());
  std::vector<Quaterniond> world_q_bone(skeleton.size(), Quaterniond::Identity());
  for (std::size_t k = 0; k < stream.bodies.size(); ++k) {
    const k2::Body& body = stream.bodies[k];
    const k2::JointData& data = body.joints[k2::index(joint)];
    bool have_chain = recording.has_orientations;
    for (const std::size_t b : chain) {
      const auto measured =
          k2::joint_orientation<double>(body.joints[b], static_cast<k2::JointType>(b)).first;
      if (!measured)
        have_chain = false;
      else
        world_q_bone[b] = *measured;
    }
    Eigen::Vector3d fk = Eigen::Vector3d::Constant(std::nan(""));
    if (have_chain) {
      const auto& a = body.joints[k2::index(anchor)].camera_position_m;
      fk = skeleton.chain_position(k2::index(anchor), Eigen::Vector3d(a[0], a[1], a[2]), k2::index(joint),
                                   world_q_bone);
    }
    // Ticks are 100 ns, so four decimals of milliseconds are exact.
    out << format_number(to_milliseconds(stream.times[k] - first), "%.4f") << ','
        << static_cast<int>(data.tracking_state);
    for (const double v : data.camera_position_m) out << ',' << format_number(v, "%.10g");
    for (Eigen::Index i = 0; i < 3; ++i) out << ',' << format_number(fk(i), "%.10g");
    out << '\n';
  }
  write_output_file(options.output, out.str());
}

Nanoseconds bvh_frame_time(const KinectOptions& options, const io::KinectRecording& recording) {
  if (!recording.has_timestamps || recording.frames.size() < 2)
    return Nanoseconds(static_cast<std::int64_t>(std::llround(1e9 / options.rate_hz)));
  std::vector<std::int64_t> steps;
  for (std::size_t k = 1; k < recording.frames.size(); ++k)
    steps.push_back(recording.frames[k].relative_time_ticks - recording.frames[k - 1].relative_time_ticks);
  const auto mid = steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2);
  std::nth_element(steps.begin(), mid, steps.end());
  return from_kinect_ticks(*mid);
}

void write_bvh_file(const KinectOptions& options, const io::KinectRecording& recording,
                    const k2::BodyStream& stream, const Skeletond& skeleton) {
  std::ostringstream out;
  io::BvhWriter<double> writer(out, skeleton, stream.bodies.size(), bvh_frame_time(options, recording));
  for (const k2::Body& body : stream.bodies) {
    const auto pose = k2::body_pose(skeleton, body);
    writer.write_frame(pose.root_position, pose.world_q_bone);
  }
  writer.finish();
  write_output_file(options.bvh, out.str());
}

void run(const KinectOptions& options) {
  if (!options.output.empty()) refuse_output_naming_input(options.output, {options.input}, "-o");
  if (!options.bvh.empty()) refuse_output_naming_input(options.bvh, {options.input, options.output}, "--bvh");
  const io::KinectRecording recording = options.format == "keraal"
                                            ? io::read_keraal_file(options.input, options.rate_hz)
                                            : io::read_laban_csv_file(options.input);
  k2::BodyStreams streams;
  for (const auto& frame : recording.frames) streams.push(frame);
  const auto presenter = streams.presenter();
  if (!presenter)
    throw InputError({options.input, std::nullopt, std::nullopt, std::nullopt}, "no body in any frame");
  const k2::BodyStream& stream = streams.stream(*presenter);

  Skeletond skeleton = k2::skeleton<double>();
  const auto lengths = k2::estimate_bone_lengths(skeleton, stream);
  apply_bone_lengths(skeleton, lengths);

  if (!options.trace.empty()) write_trace(options, recording, stream, skeleton);
  if (!options.bvh.empty()) write_bvh_file(options, recording, stream, skeleton);

  nlohmann::json summary;
  summary["input"] = options.input;
  summary["format"] = options.format;
  summary["frames"] = recording.frames.size();
  summary["duration_ms"] =
      to_milliseconds(k2::frame_time(recording.frames.back()) - k2::frame_time(recording.frames.front()));
  summary["bodies"] = streams.tracking_ids();
  summary["presenter"] = *presenter;
  summary["has_orientations"] = recording.has_orientations;
  summary["has_tracking_states"] = recording.has_tracking_states;
  std::array<std::size_t, 3> states{};
  for (const auto& body : stream.bodies)
    for (const auto& joint : body.joints) ++states[static_cast<std::size_t>(joint.tracking_state)];
  summary["joint_states"] = {{"not_tracked", states[0]}, {"inferred", states[1]}, {"tracked", states[2]}};
  nlohmann::json bones = nlohmann::json::object();
  for (std::size_t b = 0; b < skeleton.size(); ++b)
    if (lengths.length[b])
      bones[k2::joint_names[b]] = {{"length_m", *lengths.length[b]}, {"frames", lengths.frame_count[b]}};
  summary["bone_lengths"] = bones;
  std::cout << summary.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) << '\n';
}

}  // namespace

void register_kinect(CLI::App& app) {
  auto options = std::make_shared<KinectOptions>();
  CLI::App* command = app.add_subcommand(
      "kinect", "Read a recorded Kinect v2 body file: summary, joint trace with forward kinematics, BVH");
  command->add_option("input", options->input, "KERAAL .txt or Labanotation .csv")->required();
  command
      ->add_option("--format", options->format,
                   "keraal (positions + scalar-first orientations, no timestamps) or laban")
      ->required()
      ->check(CLI::IsMember({"keraal", "laban"}));
  command->add_option("--rate-hz", options->rate_hz, "frame rate of files without timestamps (KERAAL)")
      ->capture_default_str()
      ->check(FiniteRange(0.01, 1e6));
  auto* trace =
      command->add_option("--trace", options->trace, "joint to trace (SDK JointType name, e.g. WristRight)");
  auto* anchor =
      command->add_option("--anchor", options->anchor,
                          "joint the forward kinematics starts from (default: the joint's shoulder)");
  auto* output = command->add_option("-o,--output", options->output, "trace CSV to write");
  trace->needs(output);
  anchor->needs(trace);
  output->needs(trace);
  command->add_option("--bvh", options->bvh, "write the whole body as BVH");
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
