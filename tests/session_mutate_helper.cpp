// Test helper for the hostile-input CLI tests (cli/check_hostile.cmake):
// copies a session log record by record with one small mutation, the way a
// flipped bit or a careless tool would damage it, so each test runs the
// real program on the smallest change that shows one finding of issue 22.
//
// Usage: session_mutate_helper IN.xdf OUT.xdf MUTATION
//   kinect_1e308   every Kinect joint position 1e308 m
//   kinect_nan     every Kinect joint position NaN
//   kinect_late    the 10th Kinect body 1e5 s later (receive time and RelativeTime)
//   untracked      every Kinect joint NotTracked (0) or Inferred (1), never Tracked
//   board_1e308    the board event's world_p_board[0] = 1e308
//   frame_ms_tiny  the session event's frame_ms = 0.001
//   number:FIELD   FIELD (event, dominant, id, pattern, role) of the first event having it is a number
//   string:world_p_board  world_p_board is a string
//   event_utf8     one more event whose JSON holds the invalid UTF-8 byte 0xFF
//   source_utf8    every watch's source address is "\xFF" (invalid UTF-8 in the stream header XML)
//   truth_partial  simulation_truth without sensor_q_bone_wxyz and world_q_earth_at_zero_wxyz
//   own_shapes     the board lists two shapes of its own besides the paper's four: own_square (the
//                  large rectangle again, every large_rectangle window repeated for it) and
//                  poster_ring (a 2.5 m circle, never drawn)
//   watch_norm     the 5th watch sample's quaternion times 1.002 (norm 1.002: not unit within 1e-3)
// Exit status 0, or 1 with a message (an input it cannot read, an unknown mutation).

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <presentpostures/io/session_log.hpp>
#include <string>

namespace {

using namespace presentpostures;
using nlohmann::json;

/// Applies a JSON mutation to one event; returns true when it applied.
bool mutate_event(json& event, const std::string& mutation) {
  const std::string kind = event.value("event", "");
  if (mutation == "board_1e308" && kind == "board") {
    event["world_p_board"][0] = 1e308;
    return true;
  }
  if (mutation == "frame_ms_tiny" && kind == "session") {
    event["frame_ms"] = 0.001;
    return true;
  }
  if (mutation == "string:world_p_board" && event.contains("world_p_board")) {
    event["world_p_board"] = "0,0,0";
    return true;
  }
  if (mutation == "truth_partial" && kind == "simulation_truth") {
    for (auto& watch : event["watches"]) {
      watch.erase("sensor_q_bone_wxyz");
      watch.erase("world_q_earth_at_zero_wxyz");
    }
    return true;
  }
  if (mutation.rfind("number:", 0) == 0) {
    const std::string field = mutation.substr(7);
    if (field == "role" && event.contains("assignments") && !event["assignments"].empty()) {
      event["assignments"][0]["role"] = 7;
      return true;
    }
    // "event" on the board event, so the rest of the session is intact.
    if (event.contains(field) && (field != "event" || kind == "board")) {
      event[field] = 7;
      return true;
    }
  }
  return false;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: session_mutate_helper IN.xdf OUT.xdf MUTATION\n");
    return 1;
  }
  const std::string mutation = argv[3];
  try {
    std::ifstream in(argv[1], std::ios::binary);
    io::SessionLogReader reader(in, argv[1]);
    io::SessionLogWriter writer(argv[2], "mutated copy");
    bool event_done = false;
    std::size_t kinect_index = 0, watch_index = 0;
    while (const auto record = reader.next()) {
      if (const auto* w = std::get_if<io::WatchSample>(&record->data)) {
        io::WatchSample sample = *w;
        if (mutation == "watch_norm" && watch_index == 4)
          for (float& c : sample.wxyz) c *= 1.002f;
        ++watch_index;
        writer.write_watch(mutation == "source_utf8" ? std::string("\xFF") : record->stream->source,
                           record->stream->sensor_id, sample);
      } else if (const auto* k = std::get_if<io::KinectBodySample>(&record->data)) {
        io::KinectBodySample body = *k;
        for (auto& joint : body.joints) {
          if (mutation == "kinect_1e308") joint.position_m = {1e308, 1e308, 1e308};
          if (mutation == "kinect_nan") joint.position_m = {NAN, NAN, NAN};
          if (mutation == "untracked" && joint.tracking_state == 2) joint.tracking_state = 1;
        }
        if (mutation == "kinect_late" && kinect_index == 10) {
          body.receive_time += std::chrono::seconds(100000);
          body.relative_time_ticks += std::int64_t{100000} * 10'000'000;
        }
        ++kinect_index;
        writer.write_kinect(body);
      } else if (const auto* e = std::get_if<io::SessionEvent>(&record->data)) {
        json event = json::parse(e->json);
        if (mutation == "own_shapes") {
          const std::string kind = event.value("event", "");
          if (kind == "board" && event.contains("shapes")) {
            for (json shape : event["shapes"])
              if (shape.value("id", "") == "large_rectangle") {
                shape["id"] = "own_square";
                event["shapes"].push_back(shape);
                break;
              }
            event["shapes"].push_back(
                {{"id", "poster_ring"}, {"kind", "circle"}, {"size_m", 2.5}, {"board_centre", {3.0, -2.0}}});
            event_done = true;
          }
          if (kind == "shape" && event.value("id", "") == "large_rectangle") {
            json copy = event;
            copy["id"] = "own_square";
            writer.write_event(e->time, copy.dump());
          }
        } else if (!event_done && mutate_event(event, mutation)) {
          event_done = true;
        }
        writer.write_event(e->time, event.dump());
      }
    }
    if (mutation == "event_utf8") {
      writer.write_event(Nanoseconds(0), "{\"event\":\"note\",\"text\":\"\xFF\"}");
      event_done = true;
    }
    writer.close();
    const bool sample_mutation = mutation == "kinect_1e308" || mutation == "kinect_nan" ||
                                 mutation == "kinect_late" || mutation == "untracked" ||
                                 mutation == "source_utf8" || mutation == "watch_norm";
    if (!event_done && !sample_mutation) {
      std::fprintf(stderr, "session_mutate_helper: mutation %s found nothing to change\n", mutation.c_str());
      return 1;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "session_mutate_helper: %s\n", e.what());
    return 1;
  }
  return 0;
}
