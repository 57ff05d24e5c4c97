#include "live_view.hpp"

#include <chrono>
#include <cmath>
#include <nlohmann/json.hpp>
#include <presentpostures/adapters/ws_view.hpp>
#include <stdexcept>

#include "viewer_page.hpp"

namespace presentpostures::cli {
namespace {

nlohmann::json mm(const Eigen::Vector3d& p) {
  return {std::lround(p.x() * 1000), std::lround(p.y() * 1000), std::lround(p.z() * 1000)};
}

}  // namespace

LiveView::LiveView(std::vector<std::string> setups, const Skeleton<double>& skeleton,
                   std::optional<BoardPlacement<double>> board, const BoardPattern<double>* pattern,
                   std::size_t ink_setup, LiveViewOptions options)
    : setups_(std::move(setups)), ink_setup_(ink_setup), options_(options) {
  nlohmann::json data;
  data["version"] = 1;
  data["mode"] = "live";
  data["frame_ms"] = 1000 / options_.fps;
  nlohmann::json names = nlohmann::json::array(), parents = nlohmann::json::array();
  for (std::size_t b = 0; b < skeleton.size(); ++b) {
    names.push_back(skeleton.bone(b).name);
    parents.push_back(skeleton.bone(b).parent == no_parent ? -1
                                                           : static_cast<long long>(skeleton.bone(b).parent));
  }
  data["joints"] = names;
  data["parents"] = parents;
  data["setups"] = setups_;
  data["times_ms"] = nlohmann::json::array();
  data["positions_mm_int16le"] = nlohmann::json::object();
  data["states_uint8"] = "";
  if (board) {
    const auto& q = board->world_q_board;
    data["board"] = {
        {"world_q_board_wxyz", {q.w(), q.x(), q.y(), q.z()}},
        {"world_p_board", {board->world_p_board.x(), board->world_p_board.y(), board->world_p_board.z()}}};
    if (pattern) {
      data["board"]["pattern"] = pattern_outlines(*pattern);
    }
  }
  data["ink"] = {{"setup", ink_setup_ < setups_.size() ? setups_[ink_setup_] : ""},
                 {"strokes", nlohmann::json::array()}};
  data["table1"] = nlohmann::json::array();
  std::string why_not;
  const auto page = viewer_page(data, why_not);
  if (!page) throw std::runtime_error("live view: " + why_not);
  server_ = std::make_unique<adapters::WsViewServer>(*page, options_.port, options_.any_interface);
}

LiveView::~LiveView() = default;

std::uint16_t LiveView::port() const { return server_->port(); }
std::size_t LiveView::clients() const { return server_->clients(); }

void LiveView::frame(Nanoseconds time, const std::vector<std::optional<std::vector<Eigen::Vector3d>>>& joints,
                     const std::vector<std::optional<Eigen::Vector3d>>& trace,
                     const std::array<kinect_v2::TrackingState, kinect_v2::joint_count>& states) {
  const Nanoseconds period(static_cast<std::int64_t>(std::llround(1e9 / options_.fps)));
  // Half a frame of slack so that a 10 ms grid gives every third frame, not every fourth.
  if (last_sent_ && time - *last_sent_ < period - Nanoseconds(period.count() / 6)) return;
  last_sent_ = time;
  nlohmann::json positions = nlohmann::json::object();
  for (std::size_t s = 0; s < setups_.size() && s < joints.size(); ++s) {
    nlohmann::json p = nlohmann::json::array();
    if (joints[s])
      for (const auto& joint : *joints[s])
        for (const auto& c : mm(joint)) p.push_back(c);
    else
      for (std::size_t j = 0; j < 3 * kinect_v2::joint_count; ++j) p.push_back(nullptr);
    if (s < trace.size() && trace[s])
      for (const auto& c : mm(*trace[s])) p.push_back(c);
    else
      for (int a = 0; a < 3; ++a) p.push_back(nullptr);
    positions[setups_[s]] = p;
  }
  nlohmann::json state = nlohmann::json::array();
  for (const auto st : states) state.push_back(static_cast<int>(st));
  const auto wall = std::chrono::duration_cast<std::chrono::milliseconds>(
      std::chrono::system_clock::now().time_since_epoch());
  server_->broadcast(nlohmann::json({{"type", "frame"},
                                     {"t_ms", to_milliseconds(time)},
                                     {"sent_ms", wall.count()},
                                     {"positions_mm", positions},
                                     {"states", state}})
                         .dump());
  ++frames_sent_;
}

void LiveView::stroke(const InkStroked& stroke) {
  nlohmann::json t = nlohmann::json::array(), xy = nlohmann::json::array();
  for (const auto& p : stroke.points) {
    t.push_back(round_to(to_milliseconds(p.time), 0.001));
    xy.push_back(round_to(p.board.x(), 1e-4));
    xy.push_back(round_to(p.board.y(), 1e-4));
  }
  server_->broadcast(nlohmann::json({{"type", "stroke"}, {"stroke", {{"t_ms", t}, {"xy_m", xy}}}}).dump());
  ++strokes_sent_;
}

}  // namespace presentpostures::cli
