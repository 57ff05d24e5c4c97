#pragma once

// `live --view-port PORT`: serves the viewer page (viewer_page.hpp) and
// streams frames and ink strokes to it over WebSocket
// (adapters/ws_view.hpp; docs/viewer.md "Live"). Frames are sent at about
// 30 fps; strokes as the live ink (cmd_live.cpp's InkSink: ink.hpp's
// InkRecognizer on one setup's trace point) completes them.

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <presentpostures/ink.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/skeleton.hpp>
#include <string>
#include <vector>

namespace presentpostures::adapters {
class WsViewServer;
}

namespace presentpostures::cli {

struct LiveViewOptions {
  std::uint16_t port = 0;      ///< 0: the kernel picks one (see LiveView::port())
  bool any_interface = false;  ///< false: 127.0.0.1 only
  double fps = 30;             ///< frames sent per second of session time, at most
};

class LiveView {
 public:
  /// Throws std::runtime_error when the page cannot be built (three.js not
  /// installed) or the port cannot be bound.
  LiveView(std::vector<std::string> setups, const Skeleton<double>& skeleton,
           std::optional<BoardPlacement<double>> board, const BoardPattern<double>* pattern,
           std::size_t ink_setup, LiveViewOptions options = {});
  ~LiveView();
  std::uint16_t port() const;
  /// One pipeline frame: per setup the joint positions (world, JointType
  /// order; nullopt: no body) and the trace point; the Kinect tracking states.
  void frame(Nanoseconds time, const std::vector<std::optional<std::vector<Eigen::Vector3d>>>& joints,
             const std::vector<std::optional<Eigen::Vector3d>>& trace,
             const std::array<kinect_v2::TrackingState, kinect_v2::joint_count>& states);
  /// A completed ink stroke (board coordinates).
  void stroke(const InkStroked& stroke);
  std::uint64_t frames_sent() const { return frames_sent_; }
  std::uint64_t strokes_sent() const { return strokes_sent_; }
  std::size_t clients() const;

 private:
  std::vector<std::string> setups_;
  std::size_t ink_setup_;
  LiveViewOptions options_;
  std::unique_ptr<adapters::WsViewServer> server_;
  std::optional<Nanoseconds> last_sent_;
  std::uint64_t frames_sent_ = 0, strokes_sent_ = 0;
};

}  // namespace presentpostures::cli
