#pragma once

// The viewer page (viewer/viewer.html, docs/viewer.md) with three.js and a
// session's data inlined: used by replay (DIR/viewer.html) and by the live
// view server.

#include <nlohmann/json.hpp>
#include <optional>
#include <string>

namespace presentpostures::cli {

/// The page with `data` inlined, or nullopt with the reason when three.js is
/// not installed (scripts/install-viewer.sh).
std::optional<std::string> viewer_page(const nlohmann::json& data, std::string& why_not);

}  // namespace presentpostures::cli
