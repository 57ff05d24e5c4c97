// libFuzzer target for the XDF reader (io/xdf.hpp) and the session log
// reader on top of it: any input either yields chunks and ends (clean or
// truncated) or throws InputError; never a crash, UB, or unbounded memory.

#include <cstddef>
#include <cstdint>
#include <presentpostures/io/session_log.hpp>
#include <sstream>
#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace presentpostures;
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  io::XdfReaderLimits limits;
  limits.max_chunk_bytes = std::uint64_t{1} << 20;
  {
    std::istringstream in(bytes, std::ios::binary);
    try {
      io::XdfReader reader(in, "fuzz", limits);
      std::uint64_t total = 0;
      while (const io::XdfChunk* chunk = reader.next()) {
        total += chunk->sample_count + chunk->values.size() + chunk->strings.size();
        if (chunk->offset + chunk->size > reader.file_size()) __builtin_trap();
      }
      if (reader.stopped_at() > reader.file_size()) __builtin_trap();
      (void)total;
    } catch (const InputError& e) {
      if (!e.position().byte_offset || *e.position().byte_offset > size) __builtin_trap();
    }
  }
  {
    std::istringstream in(bytes, std::ios::binary);
    try {
      io::SessionLogReader reader(in, "fuzz", limits);
      while (reader.next()) {
      }
    } catch (const InputError&) {
    }
  }
  return 0;
}
