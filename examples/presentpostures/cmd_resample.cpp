// presentpostures resample INPUT.csv --frame-ms F [--start-ms S] [--max-gap-ms G] [-o OUTPUT.csv]
//                          [--kernel portable|avx2|avx512]
//
// Eqs. (5)-(6) on one orientation stream. INPUT: header t_ms,w,x,y,z, one
// sample per line, t_ms decimal milliseconds, strictly increasing. OUTPUT
// (stdout unless -o): header t_ms,w,x,y,z, one frame at S + k*F for every k
// whose time lies within the first and last sample times (S defaults to the
// first sample's time). t_ms is printed exactly (integer nanoseconds as a
// decimal), the quaternion with %.17g; frames the gap policy invalidates
// (--max-gap-ms) are nan in all four quaternion columns. Output quaternions
// are unit and each on the previous output frame's hemisphere.
//
// The slerp kernel (docs/kernels.md) is the fastest this CPU runs, or the
// one --kernel (or the environment variable PRESENTPOSTURES_KERNEL) names;
// after a successful run one line on stderr says which ran.
//
// Malformed input throws InputError (exit 2, one line on stderr). Nothing is
// written until the whole output is known: stdout gets it in one piece, -o
// goes through a temporary file that is renamed into place.

#include <array>
#include <cinttypes>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/kernel.hpp>
#include <presentpostures/resample.hpp>
#include <string>
#include <vector>

#include "commands.hpp"
#include "output.hpp"

namespace presentpostures::cli {
namespace {

struct ResampleOptions {
  std::string input;
  std::string frame_ms;
  std::string start_ms;
  std::string max_gap_ms;
  std::string output;
  std::string kernel;
};

Nanoseconds option_ms(const std::string& text, const std::string& option) {
  Nanoseconds value{};
  if (!io::parse_decimal_ms(text, value))
    throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                     option + ": not a decimal number of milliseconds: '" + text + "'");
  return value;
}

/// Integer nanoseconds as exact decimal milliseconds ("12", "-3.5", "33.333333").
std::string exact_ms(Nanoseconds t) {
  const std::int64_t ns = t.count();
  const std::uint64_t magnitude =
      ns < 0 ? 0 - static_cast<std::uint64_t>(ns) : static_cast<std::uint64_t>(ns);
  std::string text = (ns < 0 ? "-" : "") + std::to_string(magnitude / 1'000'000);
  std::string fraction = std::to_string(magnitude % 1'000'000);
  fraction.insert(0, 6 - fraction.size(), '0');
  while (!fraction.empty() && fraction.back() == '0') fraction.pop_back();
  if (!fraction.empty()) text += "." + fraction;
  return text;
}

void append_number(std::string& out, double value) {
  char buffer[32];
  if (std::isnan(value)) {
    out += "nan";
    return;
  }
  std::snprintf(buffer, sizeof buffer, "%.17g", value == 0 ? 0.0 : value);  // no "-0"
  out += buffer;
}

/// The row's w,x,y,z fields as written, for a message.
std::string csv_row_values(const io::CsvReader& csv) {
  std::string text;
  for (std::size_t i = 1; i <= 4; ++i) text += (i > 1 ? "," : "") + io::printable_excerpt(csv.field(i));
  return text;
}

OrientationSeriesd read_samples(const std::string& path) {
  std::ifstream file(path);
  if (!file) throw InputError({path, std::nullopt, std::nullopt, std::nullopt}, "cannot open file");
  io::CsvReader csv(file, path);
  csv.expect_header({"t_ms", "w", "x", "y", "z"});
  OrientationSeriesd series;
  while (csv.next_row()) {
    const Nanoseconds t = csv.time_ms(0);
    const std::array<double, 4> wxyz{csv.number(1), csv.number(2), csv.number(3), csv.number(4)};
    const Quaterniond q = from_wxyz(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    switch (series.push(t, q)) {
      case SampleStatus::accepted: break;
      case SampleStatus::not_finite: csv.fail_row("NaN or infinite quaternion");
      case SampleStatus::zero:
        csv.fail_row(q.coeffs().isZero(0)
                         ? std::string("zero quaternion")
                         : "quaternion (" + csv_row_values(csv) + ") is too small or too large to normalise");
      case SampleStatus::duplicate_time: csv.fail_row("duplicate time " + exact_ms(t) + " ms");
      case SampleStatus::out_of_order:
        csv.fail_row("time " + exact_ms(t) +
                     " ms is earlier than the previous sample's (rows must be sorted)");
    }
    // A rotation within 1e-3 of unit (float data), not just any quaternion push() can normalise.
    csv.check_unit_quaternion(wxyz, {1, 2, 3, 4});
  }
  return series;
}

void run(const ResampleOptions& options) {
  if (!options.kernel.empty()) {
    const InputPosition where{"command line", std::nullopt, std::nullopt, std::nullopt};
    const auto kernel = parse_resample_kernel(options.kernel);
    if (!kernel)
      throw InputError(where, "--kernel: '" + options.kernel + "' is not portable, avx2 or avx512");
    if (!use_resample_kernel(*kernel))
      throw InputError(where, "--kernel " + options.kernel + ": this CPU or build lacks it");
  }
  const Nanoseconds frame = option_ms(options.frame_ms, "--frame-ms");
  if (frame.count() <= 0)
    throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                     "--frame-ms must be positive");
  GapPolicy gap;
  if (!options.max_gap_ms.empty()) {
    const Nanoseconds max_gap = option_ms(options.max_gap_ms, "--max-gap-ms");
    if (max_gap.count() < 0)
      throw InputError({"command line", std::nullopt, std::nullopt, std::nullopt},
                       "--max-gap-ms must not be negative");
    gap = GapPolicy::invalid_beyond(max_gap);
  }
  if (!options.output.empty()) refuse_output_naming_input(options.output, {options.input}, "-o");
  const OrientationSeriesd series = read_samples(options.input);

  std::string out = "t_ms,w,x,y,z\n";
  if (!series.empty()) {
    const Nanoseconds start =
        options.start_ms.empty() ? series.times().front() : option_ms(options.start_ms, "--start-ms");
    const FrameGrid grid(start, frame);
    const std::int64_t first = grid.first_at_or_after(series.times().front());
    const std::int64_t last = grid.last_at_or_before(series.times().back());
    if (last >= first) {
      // The output is held in memory: its frame count is capped (docs/robustness.md).
      const auto count = static_cast<std::size_t>(io::check_count(
          static_cast<std::uint64_t>(last - first) + 1, io::InputLimits::max_frames,
          {"command line", std::nullopt, std::nullopt, std::nullopt}, "--frame-ms: output frames"));
      std::vector<Quaterniond> q(count);
      std::vector<FrameStatus> status(count);
      resample_channel(grid, first, count, series.times().data(), series.samples().data(), series.size(), gap,
                       q.data(), status.data());
      out.reserve(out.size() + count * 96);
      auto cursor = grid.cursor(first);
      for (std::size_t i = 0; i < count; ++i, cursor.next()) {
        out += exact_ms(cursor.time());
        for (const double value : {q[i].w(), q[i].x(), q[i].y(), q[i].z()}) {
          out += ',';
          append_number(out, value);
        }
        out += '\n';
      }
    }
  }
  if (options.output.empty()) {
    std::cout << out;
    check_stdout();
  } else {
    write_output_file(options.output, out);
  }
  std::fprintf(stderr, "presentpostures resample: slerp kernel %s\n", to_string(active_resample_kernel()));
}

}  // namespace

void register_resample(CLI::App& app) {
  auto options = std::make_shared<ResampleOptions>();
  CLI::App* command =
      app.add_subcommand("resample", "Slerp an orientation stream onto a fixed frame grid (eqs. 5-6)");
  command->add_option("input", options->input, "CSV with header t_ms,w,x,y,z, sorted by time")->required();
  command->add_option("--frame-ms", options->frame_ms, "frame time F (decimal ms)")->required();
  command->add_option("--start-ms", options->start_ms,
                      "grid origin S (decimal ms; default: first sample time)");
  command->add_option(
      "--max-gap-ms", options->max_gap_ms,
      "frames whose bracketing samples are further apart are nan (default: interpolate any gap)");
  command->add_option("-o,--output", options->output, "output CSV (default: stdout)");
  command->add_option("--kernel", options->kernel,
                      "slerp kernel: portable, avx2 or avx512 (default: the fastest this CPU runs, or "
                      "PRESENTPOSTURES_KERNEL)");
  command->callback([options] { run(*options); });
}

}  // namespace presentpostures::cli
