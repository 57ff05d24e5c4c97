// The VMC sender: the Kinect -> Unity conversion against rotation matrices,
// the T-pose giving identity everywhere, and the real KERAAL recording sent
// over loopback and decoded by an independent decoder, liblo's oscdump
// (a child process): bone names, unit quaternions, and the decoded pose
// (forward kinematics over the local transforms) equal to the frame.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <map>
#include <presentpostures/adapters/kinect_osc.hpp>
#include <presentpostures/adapters/vmc.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

using namespace presentpostures;
using namespace presentpostures::adapters;

namespace {

using V = Eigen::Vector3d;
using Q = Quaterniond;

/// A free UDP port on 127.0.0.1 (bound to port 0, read back, released).
std::uint16_t free_udp_port() {
  presentpostures::detail::FileDescriptor socket = presentpostures::detail::open_udp_socket();
  const sockaddr_in local = presentpostures::detail::ipv4_socket_address(0x7F000001u, 0);
  REQUIRE(::bind(socket.get(), reinterpret_cast<const sockaddr*>(&local), sizeof local) == 0);
  sockaddr_in bound;
  socklen_t size = sizeof bound;
  REQUIRE(::getsockname(socket.get(), reinterpret_cast<sockaddr*>(&bound), &size) == 0);
  return ntohs(bound.sin_port);
}

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

/// oscdump -L PORT as a child writing to `output`; ready once it has printed a probe.
class Oscdump {
 public:
  explicit Oscdump(const std::string& output) : output_(output) {
    for (int attempt = 0; attempt < 10 && pid_ <= 0; ++attempt) {
      port_ = free_udp_port();
      const pid_t pid = ::fork();
      REQUIRE(pid >= 0);
      if (pid == 0) {
        const int fd = ::open(output.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        ::dup2(fd, 1);
        ::dup2(fd, 2);
        const std::string port = std::to_string(port_);
        ::execl(PRESENTPOSTURES_OSCDUMP, "oscdump", "-L", port.c_str(), static_cast<char*>(nullptr));
        ::_exit(127);
      }
      pid_ = pid;
      if (!wait_ready()) stop();  // the port was taken in between, or oscdump failed: try another
    }
    REQUIRE(pid_ > 0);
  }
  ~Oscdump() { stop(); }

  std::uint16_t port() const { return port_; }

  /// Waits (generously) until `needle` appears `count` times in the output.
  bool wait_for(const std::string& needle, std::size_t count) const {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline) {
      const std::string text = read_file(output_);
      std::size_t n = 0;
      for (std::size_t at = text.find(needle); at != std::string::npos; at = text.find(needle, at + 1)) ++n;
      if (n >= count) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

 private:
  bool wait_ready() {
    lo_address probe = lo_address_new("127.0.0.1", std::to_string(port_).c_str());
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    bool ready = false;
    while (!ready && std::chrono::steady_clock::now() < deadline) {
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        break;
      }
      lo_send(probe, "/probe", "i", 1);
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      ready = read_file(output_).find("/probe") != std::string::npos;
    }
    lo_address_free(probe);
    return ready;
  }

  void stop() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGTERM);
    ::waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }

  std::string output_;
  std::uint16_t port_ = 0;
  pid_t pid_ = -1;
};

struct DecodedBone {
  std::string name;
  V position;
  Q rotation;
};

/// The Bone/Pos lines of oscdump's output, per bundle (a bundle ends at /VMC/Ext/T).
std::vector<std::vector<DecodedBone>> decode_bundles(const std::string& text, std::vector<double>& times) {
  std::vector<std::vector<DecodedBone>> frames(1);
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string timetag, path, types;
    fields >> timetag >> path >> types;
    if (path == "/VMC/Ext/Bone/Pos") {
      REQUIRE(types == "sfffffff");
      std::string quoted;
      double p[3], q[4];
      fields >> quoted >> p[0] >> p[1] >> p[2] >> q[0] >> q[1] >> q[2] >> q[3];
      REQUIRE(!fields.fail());
      REQUIRE(quoted.size() > 2);
      frames.back().push_back(
          {quoted.substr(1, quoted.size() - 2), V(p[0], p[1], p[2]), Q(q[3], q[0], q[1], q[2])});
    } else if (path == "/VMC/Ext/T") {
      double t = 0;
      fields >> t;
      times.push_back(t);
      frames.emplace_back();
    }
  }
  frames.pop_back();
  return frames;
}

/// The rotation matrix of the Kinect -> Unity conversion: S R S, S = diag(1, 1, -1).
Eigen::Matrix3d mirrored(const Eigen::Matrix3d& r) {
  const Eigen::Matrix3d s = Eigen::Vector3d(1, 1, -1).asDiagonal();
  return s * r * s;
}

}  // namespace

TEST_CASE("kinect_to_unity equals S R S on rotation matrices, and mirrors positions in z", "[vmc]") {
  std::mt19937 random(3);
  std::normal_distribution<double> normal;
  for (int n = 0; n < 1000; ++n) {
    const Q q = Q(normal(random), normal(random), normal(random), normal(random)).normalized();
    const Q u = kinect_to_unity(q);
    CHECK((u.toRotationMatrix() - mirrored(q.toRotationMatrix())).cwiseAbs().maxCoeff() < 1e-12);
    CHECK((kinect_to_unity(Q(-q.coeffs())).toRotationMatrix() - u.toRotationMatrix()).cwiseAbs().maxCoeff() <
          1e-12);
    const V p(normal(random), normal(random), normal(random));
    CHECK(kinect_to_unity(p) == V(p.x(), p.y(), -p.z()));
    // Rotating then converting equals converting then rotating.
    CHECK((kinect_to_unity(V(q * p)) - u * kinect_to_unity(p)).norm() < 1e-12);
  }
}

TEST_CASE("the T-pose sends identity rotations and the skeleton's offsets", "[vmc]") {
  const auto skeleton = kinect_v2::skeleton<double>();
  const auto rest = skeleton.rest_pose();
  const auto positions = skeleton.joint_positions(V(0.1, 0.9, 2.5), rest);
  const VmcFrame frame = vmc_frame(skeleton, positions, rest);
  for (std::size_t b = 0; b < vmc_bone_count; ++b) {
    INFO(vmc_bones[b].unity_name);
    const auto& q = frame.bones[b].rotation_xyzw;
    CHECK(std::abs(q[0]) + std::abs(q[1]) + std::abs(q[2]) < 1e-6f);
    CHECK(q[3] == Approx(1.0f));
  }
  // At rest every parent frame is the identity: local offsets are world offsets, mirrored.
  const std::size_t upper_arm = 6;  // LeftUpperArm: from ShoulderLeft, parent LeftShoulder from SpineShoulder
  const V expected = kinect_to_unity(V(positions[4] - positions[20]));
  CHECK(frame.bones[upper_arm].position[0] == Approx(expected.x()).margin(1e-6));
  CHECK(frame.bones[upper_arm].position[2] == Approx(expected.z()).margin(1e-6));
  CHECK(expected.x() < 0);  // the presenter's left is -x, also in Unity
  CHECK(frame.bones[0].position[2] == Approx(-2.5));
}

TEST_CASE("the real KERAAL recording through oscdump decodes to the same pose", "[vmc]") {
  char directory[] = "/tmp/presentpostures_test_vmc_XXXXXX";
  REQUIRE(::mkdtemp(directory) != nullptr);
  const std::string output = std::string(directory) + "/oscdump.txt";
  const auto recording = io::read_keraal_file(
      std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/keraal_G3_kinect_ELK_P1T1.txt", 30.0);
  const auto skeleton = kinect_v2::skeleton<double>();
  constexpr std::size_t frame_count = 60;
  std::vector<std::vector<V>> positions;
  std::vector<std::array<Q, vmc_bone_count>> world;
  {
    Oscdump oscdump(output);
    VmcSender sender("127.0.0.1", oscdump.port());
    INFO(sender.describe());
    for (std::size_t k = 0; k < frame_count; ++k) {
      const kinect_v2::Body& body = recording.frames[k].bodies[0];
      const auto pose = kinect_v2::body_pose(skeleton, body);
      std::vector<V> p;
      for (const auto& joint : body.joints)
        p.emplace_back(joint.camera_position_m[0], joint.camera_position_m[1], joint.camera_position_m[2]);
      positions.push_back(p);
      world.push_back(vmc_world_rotations(skeleton, pose.world_q_bone));
      REQUIRE(sender.send(vmc_frame(skeleton, p, pose.world_q_bone), static_cast<float>(k) / 30.0f, k > 10));
      std::this_thread::sleep_for(std::chrono::milliseconds(2));  // paced like a live stream
    }
    CHECK(sender.sent() == frame_count);
    REQUIRE(oscdump.wait_for("/VMC/Ext/T", frame_count));
  }
  const std::string text = read_file(output);
  std::vector<double> times;
  const auto frames = decode_bundles(text, times);
  REQUIRE(frames.size() == frame_count);
  CHECK(text.find("/VMC/Ext/Root/Pos sfffffff \"root\" 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 "
                  "1.000000") != std::string::npos);
  CHECK(text.find("/VMC/Ext/OK iii 1 0 0") != std::string::npos);
  CHECK(text.find("/VMC/Ext/OK iii 1 3 0") != std::string::npos);
  double worst_rotation = 0, worst_position = 0;
  for (std::size_t k = 0; k < frame_count; ++k) {
    CHECK(times[k] == Approx(static_cast<double>(k) / 30.0).margin(2e-6));
    REQUIRE(frames[k].size() == vmc_bone_count);
    std::array<Q, vmc_bone_count> decoded_world;
    std::array<V, vmc_bone_count> decoded_base;
    for (std::size_t b = 0; b < vmc_bone_count; ++b) {
      const DecodedBone& bone = frames[k][b];
      REQUIRE(bone.name == vmc_bones[b].unity_name);
      CHECK(std::abs(bone.rotation.norm() - 1) < 4e-6);  // printed with 6 decimals
      const std::size_t parent = vmc_bones[b].parent;
      // Forward kinematics over the local transforms, as a receiver does.
      if (parent == vmc_no_parent) {
        decoded_world[b] = bone.rotation;
        decoded_base[b] = bone.position;
      } else {
        decoded_world[b] = decoded_world[parent] * bone.rotation;
        decoded_base[b] = decoded_base[parent] + decoded_world[parent] * bone.position;
      }
      worst_rotation = std::max(worst_rotation, decoded_world[b].angularDistance(world[k][b]));
      worst_position = std::max(worst_position,
                                (decoded_base[b] - kinect_to_unity(positions[k][vmc_base_joint(b)])).norm());
    }
  }
  INFO("worst rotation " << worst_rotation << " rad, worst position " << worst_position << " m");
  CHECK(worst_rotation < 1e-4);
  CHECK(worst_position < 1e-4);
  std::remove(output.c_str());
  ::rmdir(directory);
}
