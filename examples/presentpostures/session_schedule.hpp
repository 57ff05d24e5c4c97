#pragma once

// `presentpostures send SESSION.xdf`: the watch packets of a session log as
// a send schedule, at the pacing they were received with. Packet i is due
// at (t_receive,i - t_receive,0) / speed, t_receive,0 being the first watch
// packet's receive time; file order is chunk order (per stream in receive
// order, across streams up to one flush apart), so the schedule is sorted
// by due time (stable: ties keep file order). Every field goes out as it
// was recorded. One sender has one source address: watches that differed
// only by source address and shared a sensor_id arrive as one sensor, which
// is reported on stderr.

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/io/session_log.hpp>
#include <set>
#include <string>
#include <vector>

namespace presentpostures::cli {

/// True when the file starts with the XDF magic "XDF:".
inline bool is_session_log(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  char magic[4] = {};
  return file.read(magic, 4) && std::string(magic, 4) == "XDF:";
}

inline std::vector<adapters::ScheduledPacket> schedule_from_session_log(const std::string& path,
                                                                        double speed) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::SessionLogReader reader(file, path);
  std::vector<adapters::ScheduledPacket> schedule;
  std::optional<Nanoseconds> first;
  while (const auto record = reader.next()) {
    const auto* watch = std::get_if<io::WatchSample>(&record->data);
    if (watch == nullptr) continue;
    if (!first) first = watch->receive_time;
    adapters::ScheduledPacket scheduled;
    scheduled.due =
        Nanoseconds(std::llround(static_cast<double>((watch->receive_time - *first).count()) / speed));
    scheduled.packet.sensor_id = record->stream->sensor_id;
    scheduled.packet.timestamp_ms = watch->timestamp_ms;
    scheduled.packet.w = watch->wxyz[0];
    scheduled.packet.x = watch->wxyz[1];
    scheduled.packet.y = watch->wxyz[2];
    scheduled.packet.z = watch->wxyz[3];
    schedule.push_back(scheduled);
  }
  if (reader.xdf().end() == io::XdfEnd::truncated)
    std::fprintf(stderr,
                 "presentpostures: %s is truncated at byte %llu (a recording that did not finish); sending "
                 "the %zu complete packets\n",
                 path.c_str(), static_cast<unsigned long long>(reader.xdf().stopped_at()), schedule.size());
  std::map<std::uint32_t, std::set<std::string>> sources_by_id;
  for (const auto& [id, stream] : reader.streams())
    if (stream.kind == io::SessionStreamKind::watch) sources_by_id[stream.sensor_id].insert(stream.source);
  for (const auto& [sensor_id, sources] : sources_by_id)
    if (sources.size() > 1)
      std::fprintf(stderr,
                   "presentpostures: note: %zu watches recorded from different sources share sensor_id %u; a "
                   "receiver sees them as one sensor\n",
                   sources.size(), sensor_id);
  std::stable_sort(
      schedule.begin(), schedule.end(),
      [](const adapters::ScheduledPacket& a, const adapters::ScheduledPacket& b) { return a.due < b.due; });
  return schedule;
}

}  // namespace presentpostures::cli
