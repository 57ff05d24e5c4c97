#pragma once

// Output files and command-line numbers, the same way for every command
// (docs/robustness.md):
// - a regular file (or a new name) is written atomically: a temporary file
//   in the same directory, renamed over the target only when complete, so a
//   failed run leaves nothing behind; a symlink is followed and its target
//   replaced the same way (the link stays);
// - a device or FIFO (/dev/null, /dev/stdout, a pipe) is written through,
//   never replaced; a directory is refused;
// - an output that names one of the command's inputs is refused;
// - every write, flush and close is checked: a full disk or closed stdout is
//   an error (exit 1), never a silent exit 0.

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <iostream>
#include <presentpostures/error.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace presentpostures::cli {

inline InputError command_line_error(const std::string& problem) {
  return InputError({"command line", std::nullopt, std::nullopt, std::nullopt}, problem);
}

/// CLI11's Range lets NaN through (every comparison with NaN is false): this one does not.
inline CLI::Validator FiniteRange(double min, double max) {
  return CLI::Validator(
      [min, max](std::string& text) -> std::string {
        double value = 0;
        if (!CLI::detail::lexical_cast(text, value) || !std::isfinite(value) || value < min || value > max)
          return "value " + text + " is not a finite number in [" + CLI::detail::to_string(min) + ", " +
                 CLI::detail::to_string(max) + "]";
        return {};
      },
      "FINITE in [" + CLI::detail::to_string(min) + " - " + CLI::detail::to_string(max) + "]");
}

/// A finite number > 0 (CLI::PositiveNumber lets NaN through).
inline CLI::Validator FinitePositive() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        double value = 0;
        if (!CLI::detail::lexical_cast(text, value) || !std::isfinite(value) || !(value > 0))
          return "value " + text + " is not a finite positive number";
        return {};
      },
      "POSITIVE");
}

/// A decimal unsigned 64-bit integer, digits only (CLI11 alone turns "-1" and "1e23" into 2^64-1).
inline CLI::Validator UnsignedInteger64() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        std::uint64_t value = 0;
        const char* end = text.data() + text.size();
        const auto result = std::from_chars(text.data(), end, value);
        if (text.empty() || result.ec != std::errc() || result.ptr != end)
          return "value " + text + " is not an integer in [0, 18446744073709551615]";
        return {};
      },
      "UINT64");
}

/// Refuses `output` when it names one of `inputs` (the same file, by device and inode, or the same path).
inline void refuse_output_naming_input(const std::string& output, const std::vector<std::string>& inputs,
                                       const std::string& option) {
  struct stat out_stat {};
  const bool out_exists = ::stat(output.c_str(), &out_stat) == 0;
  for (const auto& input : inputs) {
    if (input.empty()) continue;
    struct stat in_stat {};
    const bool same_file = out_exists && ::stat(input.c_str(), &in_stat) == 0 && S_ISREG(in_stat.st_mode) &&
                           in_stat.st_dev == out_stat.st_dev && in_stat.st_ino == out_stat.st_ino;
    const bool same_path =
        std::filesystem::path(input).lexically_normal() == std::filesystem::path(output).lexically_normal();
    if (same_file || same_path)
      throw command_line_error(option + " " + output +
                               " names an input of the command; refusing to overwrite it");
  }
}

/// Refuses an output that is a directory. For the session logs `receive`
/// and `live --record` write as packets arrive (not staged: a recording
/// must survive SIGKILL); a symlink, device or FIFO is written through.
inline void refuse_directory_output(const std::string& path, const std::string& option) {
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode))
    throw command_line_error(option + " " + path + " is a directory, not an output file");
}

/// Where an output is written until it is complete: a temporary file next
/// to the target (regular files, new names, symlinks: their target), or the
/// path itself (devices, FIFOs). commit() renames it into place; destroying
/// an uncommitted one removes the temporary.
class StagedPath {
 public:
  explicit StagedPath(std::string path) : path_(std::move(path)), write_path_(path_) {
    namespace fs = std::filesystem;
    struct stat st {};
    mode_t mode = 0;
    if (::stat(path_.c_str(), &st) == 0) {
      if (S_ISDIR(st.st_mode)) throw command_line_error(path_ + " is a directory, not an output file");
      if (!S_ISREG(st.st_mode)) return;  // a device or FIFO: written through, as cp or tee would
      mode = st.st_mode & 07777;
    } else {
      const mode_t mask = ::umask(0);
      ::umask(mask);
      mode = 0666 & ~mask;
    }
    std::error_code error;
    std::string target = path_;
    if (fs::is_symlink(fs::symlink_status(path_, error))) {
      const fs::path resolved = fs::weakly_canonical(path_, error);
      if (!error) target = resolved.string();
    }
    const fs::path directory = fs::path(target).parent_path();
    std::string pattern =
        (directory.empty() ? fs::path(".") : directory).string() + "/.presentpostures-XXXXXX";
    std::vector<char> name(pattern.begin(), pattern.end());
    name.push_back('\0');
    const int fd = ::mkstemp(name.data());
    if (fd < 0)
      throw std::runtime_error("cannot create a file next to " + path_ + ": " + std::strerror(errno));
    ::fchmod(fd, mode);
    ::close(fd);
    target_ = target;
    write_path_ = temporary_ = name.data();
  }
  StagedPath(const StagedPath&) = delete;
  StagedPath& operator=(const StagedPath&) = delete;
  ~StagedPath() { discard(); }

  const std::string& path() const { return path_; }
  const std::string& write_path() const { return write_path_; }
  bool staged() const { return !temporary_.empty(); }

  void commit() {
    if (temporary_.empty()) return;
    if (std::rename(temporary_.c_str(), target_.c_str()) != 0) {
      const int error = errno;
      discard();
      throw std::runtime_error("cannot move the output into place at " + path_ + ": " + std::strerror(error));
    }
    temporary_.clear();
  }
  void discard() {
    if (!temporary_.empty()) std::remove(temporary_.c_str());
    temporary_.clear();
  }

 private:
  std::string path_, write_path_, target_, temporary_;
};

/// One output file: write() into it, commit() at the end. Until commit() a
/// regular target is untouched; an uncommitted file leaves nothing behind.
class OutputFile {
 public:
  explicit OutputFile(std::string path) : staged_(std::move(path)) {
    file_ = std::fopen(staged_.write_path().c_str(), "wb");
    if (file_ == nullptr)
      throw std::runtime_error("cannot write " + staged_.path() + ": " + std::strerror(errno));
  }
  OutputFile(const OutputFile&) = delete;
  OutputFile& operator=(const OutputFile&) = delete;
  ~OutputFile() {
    if (file_ != nullptr) std::fclose(file_);
  }

  void write(const std::string& text) { write(text.data(), text.size()); }
  void write(const char* data, std::size_t size) {
    if (size > 0 && std::fwrite(data, 1, size, file_) != size) failed_ = true;
  }

  /// Flushes, closes and renames into place; throws when any write failed.
  void commit() {
    errno = 0;
    const bool flushed = std::fflush(file_) == 0 && std::ferror(file_) == 0;
    const bool synced = !staged_.staged() || ::fsync(::fileno(file_)) == 0;
    const bool closed = std::fclose(file_) == 0;
    file_ = nullptr;
    if (failed_ || !flushed || !synced || !closed) {
      const int error = errno;
      staged_.discard();
      throw std::runtime_error("writing " + staged_.path() + " failed" +
                               (error != 0 ? std::string(": ") + std::strerror(error) : std::string()));
    }
    staged_.commit();
  }

  const std::string& path() const { return staged_.path(); }

 private:
  StagedPath staged_;
  std::FILE* file_ = nullptr;
  bool failed_ = false;
};

/// An std::ostream onto a StagedPath, for writers that take a stream (BVH, SVG).
class OutputStream {
 public:
  explicit OutputStream(const std::string& path)
      : staged_(path), stream_(staged_.write_path(), std::ios::binary) {
    if (!stream_) throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
  }
  std::ostream& stream() { return stream_; }
  void commit() {
    stream_.close();
    if (!stream_) {
      staged_.discard();
      throw std::runtime_error("writing " + staged_.path() + " failed");
    }
    staged_.commit();
  }

 private:
  StagedPath staged_;
  std::ofstream stream_;
};

/// Writes `text` to `path` as one OutputFile.
inline void write_output_file(const std::string& path, const std::string& text) {
  OutputFile file(path);
  file.write(text);
  file.commit();
}

/// printf appended to `text`: what a command prints once its outputs are
/// committed (replay's Table I), so a run that fails prints none of it.
[[gnu::format(printf, 2, 3)]] inline void append_printf(std::string& text, const char* format, ...) {
  std::va_list args, measure;
  va_start(args, format);
  va_copy(measure, args);
  const int size = std::vsnprintf(nullptr, 0, format, measure);
  va_end(measure);
  if (size > 0) {
    const std::size_t old = text.size(), added = static_cast<std::size_t>(size);
    text.resize(old + added + 1);
    std::vsnprintf(text.data() + old, added + 1, format, args);
    text.resize(old + added);
  }
  va_end(args);
}

/// std::cout flushed and checked: a write error on stdout is an error.
inline void check_stdout() {
  std::cout.flush();
  if (!std::cout || std::fflush(stdout) != 0 || std::ferror(stdout))
    throw std::runtime_error("writing to standard output failed");
}

}  // namespace presentpostures::cli
