// Test helper for the kill test (test_session_log): a minimal recorder that
// receives watch packets on 127.0.0.1 and writes them to a session log with
// SessionLogWriter, polling flush_if_due() every 10 ms like a real recorder.
// It prints its UDP port on stdout and runs until it is killed; SIGTERM
// closes the file properly.
//
// Usage: xdf_record_helper OUTPUT.xdf

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <presentpostures/io/session_log.hpp>

namespace {
std::atomic<bool> stop{false};
void on_signal(int) { stop = true; }

std::uint32_t load_u32_le(const unsigned char* p) {
  return static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
         static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace presentpostures;
  if (argc != 2) {
    std::fprintf(stderr, "usage: xdf_record_helper OUTPUT.xdf\n");
    return 2;
  }
  std::signal(SIGTERM, on_signal);
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  if (fd < 0 || ::bind(fd, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0) {
    std::perror("bind");
    return 1;
  }
  socklen_t length = sizeof address;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length);

  io::SessionLogWriter log(argv[1], "steady_clock");
  log.write_event(std::chrono::steady_clock::now().time_since_epoch(), "{\"event\":\"session_start\"}");
  std::printf("%u\n", static_cast<unsigned>(ntohs(address.sin_port)));
  std::fflush(stdout);

  std::array<unsigned char, 64> buffer{};
  while (!stop) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 10) > 0) {
      const ssize_t n = ::recv(fd, buffer.data(), buffer.size(), 0);
      if (n >= 24) {
        io::WatchSample sample;
        sample.receive_time = std::chrono::steady_clock::now().time_since_epoch();
        sample.timestamp_ms = load_u32_le(buffer.data() + 4);
        for (std::size_t k = 0; k < 4; ++k) {
          const std::uint32_t bits = load_u32_le(buffer.data() + 8 + 4 * k);
          std::memcpy(&sample.wxyz[k], &bits, 4);
        }
        log.write_watch("127.0.0.1", load_u32_le(buffer.data()), sample);
      }
    }
    log.flush_if_due();
  }
  log.close();
  return 0;
}
