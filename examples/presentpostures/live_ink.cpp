#include "live_ink.hpp"

#include <filesystem>
#include <fstream>
#include <presentpostures/error.hpp>
#include <presentpostures/io/inkml.hpp>
#include <presentpostures/io/svg.hpp>
#include <system_error>

namespace presentpostures::cli {
namespace {

/// Writes `path` through `path`.tmp and a rename, so the old file is replaced whole or not at all.
template <class Write>
void replace_file(const std::string& path, Write&& write) {
  const std::string temporary = path + ".tmp";
  {
    std::ofstream out(temporary, std::ios::binary);
    write(out);
    out.close();
    if (!out) throw InputError({temporary, std::nullopt, std::nullopt, std::nullopt}, "cannot write");
  }
  std::error_code error;
  std::filesystem::rename(temporary, path, error);
  if (error)
    throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot replace: " + error.message());
}

}  // namespace

LiveInkFiles::LiveInkFiles(std::string directory, std::string setup,
                           std::vector<std::vector<Eigen::Vector2d>> pattern)
    : directory_(std::move(directory)), setup_(std::move(setup)), pattern_(std::move(pattern)) {
  std::filesystem::create_directories(directory_);
  write();
}

void LiveInkFiles::add(const InkStroked& stroke) {
  strokes_.push_back(stroke);
  write();
}

void LiveInkFiles::write() {
  replace_file(directory_ + "/ink.inkml", [&](std::ostream& out) {
    io::write_inkml(out, strokes_, "presentpostures live, setup " + setup_);
  });
  replace_file(directory_ + "/ink.svg", [&](std::ostream& out) {
    io::write_svg_ink(out, pattern_, strokes_, "live ink (setup " + setup_ + ")");
  });
}

}  // namespace presentpostures::cli
