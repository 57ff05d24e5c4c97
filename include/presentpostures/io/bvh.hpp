#pragma once

/// BVH (Biovision hierarchy) output of a skeleton and its poses.
///
/// Layout written:
/// - One BVH joint per bone, named after the bone, placed at the bone's
///   BASE; its rotation channels turn that bone. For the Kinect skeleton
///   the BVH joint "ElbowRight" therefore sits at ShoulderRight and spans
///   the upper arm, exactly the bone whose orientation the Kinect reports at
///   ElbowRight. A child's OFFSET is its parent bone's rest vector; a bone
///   without children ends in an End Site at its own rest vector.
/// - ROOT: the root bone, OFFSET 0 0 0, channels `Xposition Yposition
///   Zposition Zrotation Yrotation Xrotation`; every other joint
///   `Zrotation Yrotation Xrotation`. Rotation order: the channels apply in
///   the order listed, R = Rz(z) * Ry(y) * Rx(x) (intrinsic), in degrees,
///   unwrapped frame to frame so no channel jumps by 360.
/// - Rest pose: the skeleton's rest orientations, with every joint frame
///   aligned with the world. A joint's rotation is parent-relative:
///   R_b = G_parent^-1 * G_b with G_b = world_q_bone_b * world_q_bone_rest_b^-1,
///   so forward kinematics over the channels gives back every joint position
///   and each bone's full orientation is G_b * world_q_bone_rest_b.
/// - Units and axes: metres, the skeleton's world frame (Kinect camera space:
///   +y up, right-handed). Blender's BVH importer with its defaults (scale
///   1.0, forward -Z, up Y) shows the body upright in metres; a presenter
///   facing the Kinect faces Blender's front view.
///
/// Reading (read_bvh, BvhMotion): any BVH file (ROOT/JOINT/End Site,
/// OFFSET, CHANNELS with the six channel names in any order, MOTION with
/// Frames, Frame Time and one row per frame), kept whole in memory, and
/// forward kinematics with the BVH semantics (see BvhMotion::pose).

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <istream>
#include <iterator>
#include <limits>
#include <optional>
#include <ostream>
#include <presentpostures/error.hpp>
#include <presentpostures/io/text_output.hpp>
#include <presentpostures/io/validate.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <string>
#include <string_view>
#include <unordered_set>
#include <utility>
#include <vector>

namespace presentpostures::io {

/// Angles (z, y, x) in radians with R = Rz(z) * Ry(y) * Rx(x); y in
/// [-pi/2, pi/2], z and x in (-pi, pi]. At gimbal lock (|y| = pi/2) z is 0.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> zyx_angles(const Quaternion<Scalar>& q) {
  const Eigen::Matrix<Scalar, 3, 3> m = q.normalized().toRotationMatrix();
  // Entries of a rotation matrix are at most 1: no overflow, so no std::hypot (slow).
  const Scalar cos_y = std::sqrt(m(0, 0) * m(0, 0) + m(1, 0) * m(1, 0));
  const Scalar y = std::atan2(-m(2, 0), cos_y);
  if (cos_y > Scalar(16) * std::numeric_limits<Scalar>::epsilon())
    return {std::atan2(m(1, 0), m(0, 0)), y, std::atan2(m(2, 1), m(2, 2))};
  // Only z - x (y = +pi/2) or z + x (y = -pi/2) is determined.
  const Scalar x = y > 0 ? std::atan2(m(0, 1), m(1, 1)) : std::atan2(-m(0, 1), m(1, 1));
  return {Scalar(0), y, x};
}

/// The rotation Rz(z) * Ry(y) * Rx(x) (radians).
template <class Scalar>
Quaternion<Scalar> from_zyx_angles(const Eigen::Matrix<Scalar, 3, 1>& zyx) {
  using V = Eigen::Matrix<Scalar, 3, 1>;
  return Quaternion<Scalar>(Eigen::AngleAxis<Scalar>(zyx(0), V::UnitZ()) *
                            Eigen::AngleAxis<Scalar>(zyx(1), V::UnitY()) *
                            Eigen::AngleAxis<Scalar>(zyx(2), V::UnitX()));
}

/// Writes a BVH file frame by frame (streaming: memory does not grow with
/// the number of frames; rows go to the stream in chunks of about 1 MiB).
/// Numbers are written in their shortest round-trip form for Scalar, so
/// read_bvh gives back the written values exactly. The frame count goes into
/// the header, so it is given up front; finish() checks it. The writer
/// borrows the stream and the skeleton, which must outlive it.
template <class Scalar>
class BvhWriter {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

  /// Writes the HIERARCHY and the MOTION header. Preconditions: exactly one
  /// root bone; frame_time > 0.
  BvhWriter(std::ostream& out, const Skeleton<Scalar>& skeleton, std::size_t frame_count,
            Nanoseconds frame_time)
      : out_(out), rows_(out), skeleton_(skeleton), frame_count_(frame_count) {
    PRESENTPOSTURES_ASSERT(frame_time.count() > 0, "BvhWriter: frame_time must be positive");
    std::size_t roots = 0;
    for (std::size_t b = 0; b < skeleton.size(); ++b)
      if (skeleton.bone(b).parent == no_parent) {
        root_ = b;
        ++roots;
      }
    PRESENTPOSTURES_ASSERT(roots == 1, "BvhWriter: BVH needs exactly one root bone");
    for (std::size_t b = 0; b < skeleton.size(); ++b) children_.push_back(skeleton.children(b));
    out_ << "HIERARCHY\n";
    write_joint(root_, 0);
    out_ << "MOTION\nFrames: " << frame_count_
         << "\nFrame Time: " << number(static_cast<double>(frame_time.count()) * 1e-9) << "\n";
    previous_.assign(skeleton.size(), Vector3::Zero());
  }

  /// One frame: the root bone's base position (metres) and one unit world
  /// orientation per bone.
  void write_frame(const Vector3& root_position, const std::vector<Quaternion<Scalar>>& world_q_bone) {
    PRESENTPOSTURES_ASSERT(written_ < frame_count_, "BvhWriter::write_frame: more frames than announced");
    PRESENTPOSTURES_ASSERT(world_q_bone.size() == skeleton_.size(),
                           "BvhWriter::write_frame: one orientation per bone");
    global_.resize(skeleton_.size());
    for (std::size_t b = 0; b < skeleton_.size(); ++b)
      global_[b] = world_q_bone[b].normalized() * skeleton_.bone(b).world_q_bone_rest.conjugate();
    // The row is written into row_ (room for every number) and appended once: one copy per row.
    row_.resize((3 + 3 * skeleton_.size()) * (shortest_max_chars + 1));
    row_end_ = row_.data();
    for (std::size_t i = 0; i < 3; ++i) append(root_position(static_cast<Eigen::Index>(i)));
    write_rotations(root_);
    row_end_[-1] = '\n';
    rows_.text().append(row_.data(), static_cast<std::size_t>(row_end_ - row_.data()));
    rows_.write_if_full();
    ++written_;
  }

  std::size_t frames_written() const { return written_; }

  /// Precondition: every announced frame was written. Flushes.
  void finish() {
    PRESENTPOSTURES_ASSERT(written_ == frame_count_, "BvhWriter::finish: fewer frames than announced");
    rows_.flush();
  }

 private:
  template <class Number>
  static std::string number(Number value) {
    std::string text;
    append_shortest(text, value);
    return text;
  }

  void append(Scalar value) {
    row_end_ = write_shortest(row_end_, value);
    *row_end_++ = ' ';
  }

  Vector3 rest_vector(std::size_t b) const {
    return skeleton_.bone_vector(b, skeleton_.bone(b).world_q_bone_rest);
  }

  void write_offset(const Vector3& offset, const std::string& indent) {
    out_ << indent << "OFFSET " << number(offset.x()) << ' ' << number(offset.y()) << ' '
         << number(offset.z()) << '\n';
  }

  void write_joint(std::size_t b, std::size_t depth) {
    const std::string indent(depth * 2, ' ');
    const std::string inner = indent + "  ";
    out_ << indent << (b == root_ ? "ROOT " : "JOINT ") << skeleton_.bone(b).name << '\n' << indent << "{\n";
    const std::size_t parent = skeleton_.bone(b).parent;
    write_offset(parent == no_parent ? Vector3::Zero() : rest_vector(parent), inner);
    out_ << inner
         << (b == root_ ? "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
                        : "CHANNELS 3 Zrotation Yrotation Xrotation\n");
    if (children_[b].empty()) {
      out_ << inner << "End Site\n" << inner << "{\n";
      write_offset(rest_vector(b), inner + "  ");
      out_ << inner << "}\n";
    }
    for (const std::size_t child : children_[b]) write_joint(child, depth + 1);
    out_ << indent << "}\n";
  }

  void write_rotations(std::size_t b) {
    const std::size_t parent = skeleton_.bone(b).parent;
    const Quaternion<Scalar> local =
        parent == no_parent ? global_[b] : Quaternion<Scalar>(global_[parent].conjugate() * global_[b]);
    Vector3 angles = zyx_angles(local) * (Scalar(180) / Scalar(3.141592653589793238462643383279502884L));
    if (written_ > 0)
      for (Eigen::Index i = 0; i < 3; ++i) {
        const Scalar step = angles(i) - previous_[b](i);
        if (std::abs(step) >= Scalar(180)) angles(i) -= Scalar(360) * std::round(step / Scalar(360));
      }
    previous_[b] = angles;
    for (Eigen::Index i = 0; i < 3; ++i) append(angles(i));
    for (const std::size_t child : children_[b]) write_rotations(child);
  }

  std::ostream& out_;
  ChunkedWriter rows_;  // the MOTION rows
  const Skeleton<Scalar>& skeleton_;
  std::size_t frame_count_;
  std::size_t root_ = 0;
  std::size_t written_ = 0;
  std::vector<std::vector<std::size_t>> children_;
  std::vector<Quaternion<Scalar>> global_;
  std::vector<Vector3> previous_;
  std::vector<char> row_;    // the frame's row being written
  char* row_end_ = nullptr;  // its end so far
};

/// One pose for write_bvh.
template <class Scalar>
struct BvhPose {
  Eigen::Matrix<Scalar, 3, 1> root_position;
  std::vector<Quaternion<Scalar>> world_q_bone;
};

/// Writes a whole BVH file (see BvhWriter).
template <class Scalar>
void write_bvh(std::ostream& out, const Skeleton<Scalar>& skeleton, const std::vector<BvhPose<Scalar>>& poses,
               Nanoseconds frame_time) {
  BvhWriter<Scalar> writer(out, skeleton, poses.size(), frame_time);
  for (const auto& pose : poses) writer.write_frame(pose.root_position, pose.world_q_bone);
  writer.finish();
}

// ---------------------------------------------------------------------------
// Reading

/// The six BVH channel names.
enum class BvhChannel : std::uint8_t {
  x_position,
  y_position,
  z_position,
  x_rotation,
  y_rotation,
  z_rotation
};

inline bool is_rotation(BvhChannel channel) { return channel >= BvhChannel::x_rotation; }

/// Axis index (0 x, 1 y, 2 z) of a channel.
inline Eigen::Index channel_axis(BvhChannel channel) { return static_cast<Eigen::Index>(channel) % 3; }

/// One joint of a BVH hierarchy (file units, as written).
template <class Scalar>
struct BvhJoint {
  std::string name;
  std::size_t parent = no_parent;  ///< index into BvhMotion::joints
  Eigen::Matrix<Scalar, 3, 1> offset = Eigen::Matrix<Scalar, 3, 1>::Zero();
  std::vector<BvhChannel> channels;                     ///< in file order
  std::size_t first_column = 0;                         ///< column of channels[0] in a motion row
  std::optional<Eigen::Matrix<Scalar, 3, 1>> end_site;  ///< End Site OFFSET, if the joint has one
};

/// Forward kinematics of one frame, in the file's units and frame.
template <class Scalar>
struct BvhFramePose {
  std::vector<Eigen::Matrix<Scalar, 3, 1>> position;                 ///< each joint's origin
  std::vector<Quaternion<Scalar>> world_q_joint;                     ///< each joint's global rotation
  std::vector<std::optional<Eigen::Matrix<Scalar, 3, 1>>> end_site;  ///< End Site positions
};

/// A whole BVH file: the hierarchy (parents before children, in file order)
/// and the motion values (frame_count rows of channel_count numbers, as in
/// the file: rotations in degrees, positions in file units).
template <class Scalar>
struct BvhMotion {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

  std::vector<BvhJoint<Scalar>> joints;
  std::size_t channel_count = 0;
  std::size_t frame_count = 0;
  double frame_time_s = 0;  ///< as written (seconds)
  std::vector<Scalar> values;

  std::optional<std::size_t> find(std::string_view name) const {
    for (std::size_t j = 0; j < joints.size(); ++j)
      if (joints[j].name == name) return j;
    return std::nullopt;
  }

  /// The frame time rounded to the nanosecond.
  Nanoseconds frame_time() const {
    return Nanoseconds(static_cast<std::int64_t>(std::llround(frame_time_s * 1e9)));
  }

  Scalar value(std::size_t frame, std::size_t column) const {
    PRESENTPOSTURES_ASSERT(frame < frame_count && column < channel_count, "BvhMotion::value: out of range");
    return values[frame * channel_count + column];
  }

  /// Joint j's transform relative to its parent at `frame`: translation
  /// OFFSET + (position channels) and rotation R = R_c1 * R_c2 * ... over
  /// the rotation channels in the listed order (intrinsic, degrees in the
  /// file). Files give joints with position channels (the root) a zero
  /// OFFSET, so "added to OFFSET" and "replacing OFFSET" agree on them.
  std::pair<Vector3, Quaternion<Scalar>> local(std::size_t frame, std::size_t j) const {
    const BvhJoint<Scalar>& joint = joints.at(j);
    Vector3 translation = joint.offset;
    Quaternion<Scalar> rotation = Quaternion<Scalar>::Identity();
    const Scalar radians_per_degree = Scalar(3.141592653589793238462643383279502884L / 180);
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      const BvhChannel channel = joint.channels[c];
      const Scalar v = value(frame, joint.first_column + c);
      if (is_rotation(channel))
        rotation = rotation * Quaternion<Scalar>(Eigen::AngleAxis<Scalar>(
                                  v * radians_per_degree, Vector3::Unit(channel_axis(channel))));
      else
        translation(channel_axis(channel)) += v;
    }
    return {translation, rotation.normalized()};
  }

  /// Forward kinematics (BVH semantics): joint global = parent global *
  /// T(translation) * R, so p_j = p_parent + G_parent * translation_j and
  /// G_j = G_parent * R_j; an End Site sits at p_j + G_j * its OFFSET.
  BvhFramePose<Scalar> pose(std::size_t frame) const {
    BvhFramePose<Scalar> out;
    out.position.resize(joints.size());
    out.world_q_joint.resize(joints.size());
    out.end_site.resize(joints.size());
    for (std::size_t j = 0; j < joints.size(); ++j) {
      const auto [translation, rotation] = local(frame, j);
      const std::size_t parent = joints[j].parent;
      if (parent == no_parent) {
        out.position[j] = translation;
        out.world_q_joint[j] = rotation;
      } else {
        out.position[j] = out.position[parent] + out.world_q_joint[parent] * translation;
        out.world_q_joint[j] = Quaternion<Scalar>((out.world_q_joint[parent] * rotation).normalized());
      }
      if (joints[j].end_site) out.end_site[j] = out.position[j] + out.world_q_joint[j] * *joints[j].end_site;
    }
    return out;
  }
};

namespace detail {

/// The largest |number| in a BVH file (offsets and positions in file units, rotations in
/// degrees): forward kinematics and bone lengths then stay far from overflow, even in float.
inline constexpr double max_bvh_value = InputLimits::max_position_m;

/// Whitespace-separated tokens with their positions; braces are tokens of their own.
class BvhTokens {
 public:
  struct Token {
    std::string_view text;  ///< empty at the end of the input
    std::uint64_t line = 1, column = 1, byte = 0;
  };

  BvhTokens(std::string_view text, std::string source) : text_(text), source_(std::move(source)) {}

  Token next() {
    while (at_ < text_.size() && is_space(text_[at_])) advance();
    Token token{{}, line_, column_, at_};
    const std::size_t begin = at_;
    if (at_ < text_.size() && (text_[at_] == '{' || text_[at_] == '}')) {
      advance();
    } else {
      while (at_ < text_.size() && !is_space(text_[at_]) && text_[at_] != '{' && text_[at_] != '}') advance();
    }
    token.text = text_.substr(begin, at_ - begin);
    return token;
  }

  std::size_t remaining() const { return text_.size() - at_; }

  [[noreturn]] void fail(const Token& at, const std::string& problem) const {
    throw InputError({source_, at.line, at.column, at.byte}, problem);
  }

  /// `what` as a printable token (control bytes and long tokens shortened).
  static std::string quoted(std::string_view what) {
    if (what.empty()) return "the end of the file";
    std::string out = "'";
    for (const char c : what.substr(0, 40))
      out += (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) ? '?' : c;
    return out + (what.size() > 40 ? "...'" : "'");
  }

  Token expect(std::string_view word, const char* context) {
    const Token token = next();
    if (token.text != word)
      fail(token,
           std::string("expected '") + std::string(word) + "' " + context + ", found " + quoted(token.text));
    return token;
  }

  template <class Scalar>
  Scalar number(const char* what) {
    const Token token = next();
    double value = 0;
    const char* first = token.text.data();
    const char* last = first + token.text.size();
    // from_chars rejects a leading '+'; BVH writers sometimes emit one.
    if (first != last && *first == '+') ++first;
    const auto [end, error] = std::from_chars(first, last, value);
    if (token.text.empty() || error != std::errc() || end != last || !std::isfinite(value) ||
        std::abs(value) > max_bvh_value)
      fail(token,
           std::string("expected a finite number within +-1e6 (") + what + "), found " + quoted(token.text));
    return static_cast<Scalar>(value);
  }

  std::size_t count(const char* what, std::size_t maximum) {
    const Token token = next();
    std::size_t value = 0;
    const auto [end, error] =
        std::from_chars(token.text.data(), token.text.data() + token.text.size(), value);
    if (token.text.empty() || error != std::errc() || end != token.text.data() + token.text.size() ||
        value > maximum)
      fail(token, std::string("expected a count from 0 to ") + std::to_string(maximum) + " (" + what +
                      "), found " + quoted(token.text));
    return value;
  }

 private:
  static bool is_space(char c) {
    return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v';
  }
  void advance() {
    if (text_[at_] == '\n') {
      ++line_;
      column_ = 1;
    } else {
      ++column_;
    }
    ++at_;
  }

  std::string_view text_;
  std::string source_;
  std::size_t at_ = 0;
  std::uint64_t line_ = 1, column_ = 1;
};

inline std::optional<BvhChannel> bvh_channel(std::string_view name) {
  static constexpr std::array<const char*, 6> names = {"Xposition", "Yposition", "Zposition",
                                                       "Xrotation", "Yrotation", "Zrotation"};
  for (std::size_t i = 0; i < names.size(); ++i)
    if (name == names[i]) return static_cast<BvhChannel>(i);
  return std::nullopt;
}

}  // namespace detail

/// Parses a whole BVH text. `source` names it in errors. Malformed input
/// (unknown keywords, missing braces or OFFSET/CHANNELS, bad or non-finite
/// numbers, a motion row with too few or too many values, fewer or more
/// rows than Frames declares) throws InputError with the line, column and
/// byte of the offending token. Frames is checked against the bytes left
/// before anything is allocated for it. The hierarchy is parsed without
/// recursion, so deep nesting cannot exhaust the stack.
template <class Scalar>
BvhMotion<Scalar> parse_bvh(std::string_view text, const std::string& source) {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Token = detail::BvhTokens::Token;
  detail::BvhTokens tokens(text, source);
  BvhMotion<Scalar> motion;
  const auto offset = [&] {
    const Scalar x = tokens.number<Scalar>("OFFSET x");
    const Scalar y = tokens.number<Scalar>("OFFSET y");
    return Vector3(x, y, tokens.number<Scalar>("OFFSET z"));
  };

  tokens.expect("HIERARCHY", "at the start of a BVH file");
  Token token = tokens.next();
  if (token.text != "ROOT")
    tokens.fail(token, "expected 'ROOT', found " + detail::BvhTokens::quoted(token.text));
  // Open joints, innermost last; each must see OFFSET and CHANNELS before it closes.
  struct Open {
    std::size_t joint;
    bool has_offset = false, has_channels = false;
  };
  std::vector<Open> open;
  std::unordered_set<std::string_view> names;
  // JOINT continues an open joint (the inner loop stopped at it); at the top level only ROOT.
  while (token.text == "ROOT" || (token.text == "JOINT" && !open.empty())) {
    const bool root = token.text == "ROOT";
    const Token name = tokens.next();
    if (name.text.empty() || name.text == "{" || name.text == "}")
      tokens.fail(name, "expected a joint name, found " + detail::BvhTokens::quoted(name.text));
    if (!names.insert(name.text).second)
      tokens.fail(name, "duplicate joint name " + detail::BvhTokens::quoted(name.text));
    BvhJoint<Scalar> joint;
    joint.name = std::string(name.text);
    joint.parent = root ? no_parent : open.back().joint;
    motion.joints.push_back(std::move(joint));
    open.push_back({motion.joints.size() - 1});
    tokens.expect("{", "after the joint name");
    // The joint's body, and the bodies of its children, until the hierarchy ends.
    while (!open.empty()) {
      token = tokens.next();
      Open& current = open.back();
      BvhJoint<Scalar>& j = motion.joints[current.joint];
      if (token.text == "OFFSET") {
        if (current.has_offset) tokens.fail(token, "second OFFSET in joint " + j.name);
        j.offset = offset();
        current.has_offset = true;
      } else if (token.text == "CHANNELS") {
        if (current.has_channels) tokens.fail(token, "second CHANNELS in joint " + j.name);
        const std::size_t n = tokens.count("number of channels", 6);
        j.first_column = motion.channel_count;
        for (std::size_t c = 0; c < n; ++c) {
          const Token channel_token = tokens.next();
          const auto channel = detail::bvh_channel(channel_token.text);
          if (!channel)
            tokens.fail(channel_token, "expected a channel name (Xposition ... Zrotation), found " +
                                           detail::BvhTokens::quoted(channel_token.text));
          for (const BvhChannel seen : j.channels)
            if (seen == *channel) tokens.fail(channel_token, "channel listed twice in joint " + j.name);
          j.channels.push_back(*channel);
        }
        motion.channel_count += n;
        current.has_channels = true;
      } else if (token.text == "JOINT") {
        if (!current.has_offset || !current.has_channels)
          tokens.fail(token, "joint " + j.name + " needs OFFSET and CHANNELS before its children");
        break;  // the outer loop opens it
      } else if (token.text == "End") {
        tokens.expect("Site", "after 'End'");
        if (j.end_site) tokens.fail(token, "second End Site in joint " + j.name);
        tokens.expect("{", "after 'End Site'");
        tokens.expect("OFFSET", "in an End Site");
        j.end_site = offset();
        tokens.expect("}", "closing the End Site");
      } else if (token.text == "}") {
        if (!current.has_offset || !current.has_channels)
          tokens.fail(token,
                      "joint " + j.name + " closed without " + (current.has_offset ? "CHANNELS" : "OFFSET"));
        open.pop_back();
      } else {
        tokens.fail(token, "expected OFFSET, CHANNELS, JOINT, End Site or '}' in joint " + j.name +
                               ", found " + detail::BvhTokens::quoted(token.text));
      }
    }
    if (open.empty()) token = tokens.next();  // another ROOT, or MOTION
  }
  if (token.text != "MOTION")
    tokens.fail(token,
                "expected 'MOTION' after the hierarchy, found " + detail::BvhTokens::quoted(token.text));
  tokens.expect("Frames:", "after MOTION");
  const Token frames_token = tokens.next();
  std::size_t frames = 0;
  {
    const auto [end, error] = std::from_chars(frames_token.text.data(),
                                              frames_token.text.data() + frames_token.text.size(), frames);
    if (frames_token.text.empty() || error != std::errc() ||
        end != frames_token.text.data() + frames_token.text.size())
      tokens.fail(frames_token,
                  "expected a frame count, found " + detail::BvhTokens::quoted(frames_token.text));
  }
  tokens.expect("Frame", "after the frame count");
  tokens.expect("Time:", "after 'Frame'");
  const Token time_token = tokens.next();
  {
    const auto [end, error] = std::from_chars(
        time_token.text.data(), time_token.text.data() + time_token.text.size(), motion.frame_time_s);
    if (time_token.text.empty() || error != std::errc() ||
        end != time_token.text.data() + time_token.text.size() || !(motion.frame_time_s > 0) ||
        !std::isfinite(motion.frame_time_s) || motion.frame_time_s * 1e9 < InputLimits::min_frame_ns ||
        motion.frame_time_s * 1e9 > InputLimits::max_frame_ns)
      tokens.fail(time_token, "expected a positive frame time of 0.0001 to 10 seconds, found " +
                                  detail::BvhTokens::quoted(time_token.text));
  }
  // Each value needs at least one character and one separator.
  const std::size_t n = motion.channel_count;
  // Without channels no byte of the file stands for a frame: one pose at most.
  if (n == 0 && frames > 1)
    tokens.fail(frames_token, "Frames: " + std::to_string(frames) +
                                  " but the hierarchy has no channels (at most 1 frame without motion data)");
  if (n > 0 && frames > (tokens.remaining() + 1) / (2 * n))
    tokens.fail(frames_token, "Frames: " + std::to_string(frames) + " rows of " + std::to_string(n) +
                                  " values cannot fit in the " + std::to_string(tokens.remaining()) +
                                  " bytes left");
  motion.frame_count = frames;
  motion.values.reserve(frames * n);
  std::uint64_t previous_line = time_token.line;
  for (std::size_t f = 0; f < frames; ++f) {
    for (std::size_t c = 0; c < n; ++c) {
      const detail::BvhTokens::Token peek = tokens.next();
      const std::string where = "frame " + std::to_string(f + 1) + " of " + std::to_string(frames);
      if (peek.text.empty())
        tokens.fail(peek, "file ends in " + where + " after " + std::to_string(c) + " of " +
                              std::to_string(n) + " values");
      if (c == 0 && peek.line == previous_line)
        tokens.fail(peek, "more values on a line than the hierarchy's " + std::to_string(n) + " channels");
      if (c > 0 && peek.line != previous_line)
        tokens.fail(peek, where + " has " + std::to_string(c) + " values, the hierarchy has " +
                              std::to_string(n) + " channels");
      previous_line = peek.line;
      double value = 0;
      const char* first = peek.text.data();
      const char* last = first + peek.text.size();
      if (*first == '+') ++first;
      const auto [end, error] = std::from_chars(first, last, value);
      if (error != std::errc() || end != last || !std::isfinite(value) ||
          std::abs(value) > detail::max_bvh_value)
        tokens.fail(peek, "expected a finite number in " + where + " (within +-1e6), found " +
                              detail::BvhTokens::quoted(peek.text));
      motion.values.push_back(static_cast<Scalar>(value));
    }
  }
  const Token rest = tokens.next();
  if (!rest.text.empty())
    tokens.fail(rest, rest.line == previous_line && n > 0
                          ? "more values on a line than the hierarchy's " + std::to_string(n) + " channels"
                          : "more motion data than Frames: " + std::to_string(frames) + " declares");
  return motion;
}

/// Reads a BVH stream whole (see parse_bvh).
template <class Scalar>
BvhMotion<Scalar> read_bvh(std::istream& in, const std::string& source) {
  const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  if (in.bad()) throw InputError({source, std::nullopt, std::nullopt, std::nullopt}, "read error");
  return parse_bvh<Scalar>(text, source);
}

/// Reads a BVH file (see parse_bvh).
template <class Scalar>
BvhMotion<Scalar> read_bvh_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  return read_bvh<Scalar>(in, path);
}

using BvhWriterd = BvhWriter<double>;
using BvhWriterf = BvhWriter<float>;
using BvhPosed = BvhPose<double>;
using BvhPosef = BvhPose<float>;
using BvhJointd = BvhJoint<double>;
using BvhJointf = BvhJoint<float>;
using BvhFramePosed = BvhFramePose<double>;
using BvhFramePosef = BvhFramePose<float>;
using BvhMotiond = BvhMotion<double>;
using BvhMotionf = BvhMotion<float>;

}  // namespace presentpostures::io
