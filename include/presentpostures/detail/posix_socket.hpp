#pragma once

// Small POSIX socket helpers shared by adapters/udp_receiver.hpp and
// adapters/udp_sender.hpp: an owning file descriptor, IPv4 socket addresses,
// errno as std::system_error, and the steady clock in Nanoseconds.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstring>
#include <presentpostures/time.hpp>
#include <string>
#include <system_error>
#include <utility>

namespace presentpostures::detail {

/// Owns one file descriptor; closes it on destruction. Move-only.
class FileDescriptor {
 public:
  FileDescriptor() = default;
  explicit FileDescriptor(int fd) noexcept : fd_(fd) {}
  FileDescriptor(FileDescriptor&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}
  FileDescriptor& operator=(FileDescriptor&& other) noexcept {
    if (this != &other) {
      reset();
      fd_ = std::exchange(other.fd_, -1);
    }
    return *this;
  }
  FileDescriptor(const FileDescriptor&) = delete;
  FileDescriptor& operator=(const FileDescriptor&) = delete;
  ~FileDescriptor() { reset(); }

  int get() const noexcept { return fd_; }
  void reset() noexcept {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_ = -1;
};

[[noreturn]] inline void throw_errno(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

/// A UDP/IPv4 socket, close-on-exec.
inline FileDescriptor open_udp_socket() {
#ifdef SOCK_CLOEXEC
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
#else
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
#endif
  if (fd < 0) throw_errno("socket(AF_INET, SOCK_DGRAM)");
  return FileDescriptor(fd);
}

/// sockaddr_in for a host-order IPv4 address and port.
inline sockaddr_in ipv4_socket_address(std::uint32_t address, std::uint16_t port) noexcept {
  sockaddr_in socket_address;
  std::memset(&socket_address, 0, sizeof socket_address);
  socket_address.sin_family = AF_INET;
  socket_address.sin_port = htons(port);
  socket_address.sin_addr.s_addr = htonl(address);
  return socket_address;
}

/// Now on std::chrono::steady_clock (CLOCK_MONOTONIC on Linux), as nanoseconds since its origin.
inline Nanoseconds steady_now() noexcept {
  return std::chrono::duration_cast<Nanoseconds>(std::chrono::steady_clock::now().time_since_epoch());
}

}  // namespace presentpostures::detail
