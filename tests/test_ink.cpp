#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <presentpostures/ink.hpp>
#include <random>
#include <vector>

using namespace presentpostures;

namespace {

constexpr Nanoseconds frame = std::chrono::milliseconds(10);

/// A board standing somewhere in the world, turned about two axes.
BoardPlacement<double> tilted_board() {
  BoardPlacement<double> placement;
  placement.world_q_board = Eigen::Quaterniond(Eigen::AngleAxisd(-M_PI / 2, Eigen::Vector3d::UnitY()) *
                                               Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()));
  placement.world_p_board = Eigen::Vector3d(0.6, 0.3, 2.8);
  return placement;
}

/// Point at arc fraction s of the 0.4 m square centred on `centre`, starting at its lower left corner.
Eigen::Vector2d square_point(const Eigen::Vector2d& centre, double s) {
  const double u = 4 * s;
  const int k = std::min(3, static_cast<int>(u));
  const double f = u - k;
  const Eigen::Vector2d corners[5] = {{-0.2, -0.2}, {0.2, -0.2}, {0.2, 0.2}, {-0.2, 0.2}, {-0.2, -0.2}};
  return centre + corners[k] + f * (corners[k + 1] - corners[k]);
}

Eigen::Vector2d circle_point(const Eigen::Vector2d& centre, double s) {
  return centre + 0.15 * Eigen::Vector2d(std::cos(2 * M_PI * s), std::sin(2 * M_PI * s));
}

/// A synthetic session: a square, a lift to a circle, the circle, a lift away.
struct Session {
  std::vector<Nanoseconds> time;
  std::vector<std::optional<Eigen::Vector3d>> world;
  std::vector<bool> truth_down;
  std::vector<Eigen::Vector2d> truth_board;  ///< the true pen point on the board
  std::vector<std::pair<Nanoseconds, Nanoseconds>> truth_strokes;
};

Session make_session(const BoardPlacement<double>& placement, double noise_m, double offset_m,
                     std::uint32_t seed) {
  std::mt19937 random(seed);
  std::normal_distribution<double> normal(0, noise_m);
  Session session;
  const double speed = 0.3;
  struct Piece {
    bool down;
    double seconds;
  };
  const double square_s = 1.6 / speed, circle_s = 2 * M_PI * 0.15 / speed;
  const Piece pieces[] = {{false, 1.0}, {true, square_s}, {false, 1.0}, {true, circle_s}, {false, 1.0}};
  const Eigen::Vector2d square_centre(-0.4, 0), circle_centre(0.4, 0);
  Nanoseconds t{0};
  Eigen::Vector2d previous(-0.7, -0.5);
  for (std::size_t k = 0; k < 5; ++k) {
    const Nanoseconds length(static_cast<std::int64_t>(pieces[k].seconds * 1e9));
    const Nanoseconds begin = t;
    if (pieces[k].down) session.truth_strokes.push_back({begin, begin + length});
    const Eigen::Vector2d from = previous;
    const Eigen::Vector2d to = k == 0   ? square_point(square_centre, 0)
                               : k == 2 ? circle_point(circle_centre, 0)
                                        : Eigen::Vector2d(0, 0.4);
    for (; t < begin + length; t += frame) {
      const double s = static_cast<double>((t - begin).count()) / static_cast<double>(length.count());
      Eigen::Vector2d board;
      double height = offset_m;
      if (k == 1) {
        board = square_point(square_centre, s);
      } else if (k == 3) {
        board = circle_point(circle_centre, s);
      } else {
        const double smooth = s * s * (3 - 2 * s);
        board = from + smooth * (to - from);
        height += 0.08 * std::sin(M_PI * s);
      }
      previous = board;
      const Eigen::Vector3d local(board.x() + normal(random), board.y() + normal(random),
                                  height + normal(random));
      session.time.push_back(t);
      session.world.push_back(placement.world_q_board * local + placement.world_p_board);
      session.truth_down.push_back(pieces[k].down);
      session.truth_board.push_back(board);
    }
    if (k == 1) previous = square_point(square_centre, 1);
    if (k == 3) previous = circle_point(circle_centre, 1);
  }
  return session;
}

bool in_strokes(const std::vector<InkStroked>& strokes, Nanoseconds t) {
  for (const auto& s : strokes)
    if (t >= s.begin() && t <= s.end()) return true;
  return false;
}

/// Distance of p to the closed square outline (brute force over its four sides).
double distance_to_square(const Eigen::Vector2d& centre, const Eigen::Vector2d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector2d a = square_point(centre, k / 4.0), b = square_point(centre, (k + 1) / 4.0 - 1e-12);
    const double u = std::clamp((p - a).dot(b - a) / (b - a).squaredNorm(), 0.0, 1.0);
    best = std::min(best, (a + u * (b - a) - p).norm());
  }
  return best;
}

}  // namespace

TEST_CASE("ink: two shapes with a lift give two strokes at the true times", "[ink]") {
  const auto placement = tilted_board();
  for (const std::uint32_t seed : {1u, 2u, 3u}) {
    const Session session = make_session(placement, 0.004, 0.06, seed);
    InkStatistics statistics;
    const auto strokes = recognize_ink(session.time, session.world, placement, InkOptionsd{}, &statistics);
    REQUIRE(strokes.size() == 2);
    CHECK(statistics.strokes == 2);
    for (std::size_t k = 0; k < 2; ++k) {
      CHECK(std::abs(to_milliseconds(strokes[k].begin() - session.truth_strokes[k].first)) < 150);
      CHECK(std::abs(to_milliseconds(strokes[k].end() - session.truth_strokes[k].second)) < 150);
    }
    std::size_t tp = 0, fp = 0, fn = 0;
    for (std::size_t i = 0; i < session.time.size(); ++i) {
      const bool down = in_strokes(strokes, session.time[i]);
      tp += down && session.truth_down[i];
      fp += down && !session.truth_down[i];
      fn += !down && session.truth_down[i];
    }
    CHECK(static_cast<double>(tp) / static_cast<double>(tp + fp) > 0.93);
    CHECK(static_cast<double>(tp) / static_cast<double>(tp + fn) > 0.95);
    // The square's ink lies on the square: the noise is 4 mm per axis, smoothing reduces it.
    double sum = 0;
    for (const auto& p : strokes[0].points) sum += distance_to_square({-0.4, 0}, p.board);
    CHECK(sum / static_cast<double>(strokes[0].points.size()) < 0.003);
    // The circle's, on the circle, but for the landing and lifting ends (the pen lands
    // while still sliding in: a few centimetres over the last 0.1 s before the stroke).
    std::vector<double> radial;
    for (const auto& p : strokes[1].points)
      radial.push_back(std::abs((p.board - Eigen::Vector2d(0.4, 0)).norm() - 0.15));
    std::sort(radial.begin(), radial.end());
    CHECK(radial[radial.size() * 9 / 10] < 0.005);
  }
}

TEST_CASE("ink: streaming gives the batch strokes, each soon after the pen lifts", "[ink]") {
  const auto placement = tilted_board();
  const Session session = make_session(placement, 0.003, 0.06, 7);
  const InkOptionsd options;
  const auto batch = recognize_ink(session.time, session.world, placement, options);
  InkRecognizer<double> recognizer(placement, options);
  std::vector<InkStroked> streamed;
  for (std::size_t i = 0; i < session.time.size(); ++i) {
    for (auto& s : recognizer.push(session.time[i], session.world[i])) {
      // Decided fit_half_window after a point, closed after min_up of pen-up: one frame of slack.
      CHECK(session.time[i] - s.end() <= options.fit_half_window + options.min_up + 2 * frame);
      streamed.push_back(s);
    }
  }
  for (auto& s : recognizer.finish()) streamed.push_back(s);
  REQUIRE(streamed.size() == batch.size());
  for (std::size_t k = 0; k < batch.size(); ++k) {
    REQUIRE(streamed[k].points.size() == batch[k].points.size());
    for (std::size_t i = 0; i < batch[k].points.size(); ++i) {
      CHECK(streamed[k].points[i].time == batch[k].points[i].time);
      CHECK(streamed[k].points[i].board == batch[k].points[i].board);
    }
  }
}

TEST_CASE("ink: the pen offset is estimated from the writing phases", "[ink]") {
  const auto placement = tilted_board();
  for (const double offset : {0.03, 0.06, 0.09}) {
    const Session session = make_session(placement, 0.004, offset, 11);
    const auto estimate = estimate_pen_offset(session.time, session.world, placement);
    REQUIRE(estimate);
    CHECK(std::abs(*estimate - offset) < 0.004);
    InkOptionsd options;
    options.pen_offset_m = *estimate;
    CHECK(recognize_ink(session.time, session.world, placement, options).size() == 2);
  }
  // Nothing near the board: no estimate.
  std::vector<Nanoseconds> t{Nanoseconds(0), frame};
  std::vector<std::optional<Eigen::Vector3d>> far{Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0, 0, 1)};
  CHECK_FALSE(estimate_pen_offset(t, far, BoardPlacement<double>{}));
}

TEST_CASE("ink: hysteresis on height and speed", "[ink]") {
  const BoardPlacement<double> board;  // identity: height is world z
  InkOptionsd options;
  options.pen_offset_m = 0;
  const auto run = [&](double start_height, double speed) {
    std::vector<Nanoseconds> time;
    std::vector<std::optional<Eigen::Vector3d>> points;
    for (int i = 0; i < 300; ++i) {
      const double t = i * 0.01;
      // Moves from start_height to between the thresholds in 0.5 s, then oscillates there.
      const double mid = 0.5 * (options.down_height_m + options.up_height_m);
      const double amplitude = 0.4 * (options.up_height_m - options.down_height_m);
      const double z = t < 0.5 ? start_height + (mid - start_height) * t / 0.5
                               : mid + amplitude * std::sin(2 * M_PI * 2 * (t - 0.5));
      time.push_back(Nanoseconds(static_cast<std::int64_t>(i) * frame.count()));
      points.push_back(Eigen::Vector3d(speed * t, 0, z));
    }
    return recognize_ink(time, points, board, options);
  };
  // Down first: the oscillation between the thresholds keeps it down: one stroke of the whole session.
  const auto down = run(0, 0.2);
  REQUIRE(down.size() == 1);
  CHECK(to_milliseconds(down[0].end() - down[0].begin()) > 2800);
  // Up first: never goes down.
  CHECK(run(0.1, 0.2).empty());
  // On the board but moving faster than up_speed: never down.
  CHECK(run(0, 1.2 * options.up_speed).empty());
  // Between the two speeds from the start: never down (going down needs less than down_speed).
  CHECK(run(0, 0.5 * (options.down_speed + options.up_speed)).empty());
}

TEST_CASE("ink: gaps, short strokes, missing and non-finite points", "[ink]") {
  const BoardPlacement<double> board;
  InkOptionsd options;
  options.pen_offset_m = 0;
  InkRecognizer<double> recognizer(board, options);
  std::vector<InkStroked> strokes;
  const auto add = [&](const std::vector<InkStroked>& more) {
    strokes.insert(strokes.end(), more.begin(), more.end());
  };
  std::int64_t i = 0;
  // 1 s on the board, a 0.5 s hole, 1 s on the board, 0.15 s touch, 1 s up.
  for (; i < 100; ++i) add(recognizer.push(i * frame, Eigen::Vector3d(0.001 * static_cast<double>(i), 0, 0)));
  for (; i < 150; ++i) add(recognizer.push(i * frame, std::nullopt));
  for (; i < 250; ++i) add(recognizer.push(i * frame, Eigen::Vector3d(0.001 * static_cast<double>(i), 0, 0)));
  add(recognizer.push(i++ * frame, Eigen::Vector3d(std::nan(""), 0, 0)));
  for (; i < 300; ++i) add(recognizer.push(i * frame, Eigen::Vector3d(0, 0, 0.5)));
  for (; i < 315; ++i) add(recognizer.push(i * frame, Eigen::Vector3d(0, 0, 0)));
  for (; i < 400; ++i) add(recognizer.push(i * frame, Eigen::Vector3d(0, 0, 0.5)));
  add(recognizer.finish());
  REQUIRE(strokes.size() == 2);
  CHECK(strokes[0].end() < 100 * frame);
  CHECK(strokes[1].begin() >= 150 * frame);
  const auto& st = recognizer.statistics();
  CHECK(st.missing == 51);
  CHECK(st.gaps == 1);
  CHECK(st.short_strokes == 1);
  CHECK(st.strokes == 2);
  CHECK(st.down_points == strokes[0].points.size() + strokes[1].points.size());
  CHECK(recognize_ink<double>({}, {}, board).empty());
}

TEST_CASE("ink: smoothing keeps corners and straight lines, removes noise", "[ink]") {
  const InkOptionsd options;
  // An exact square sampled every 3 mm: every point stays (segments are straight, corners fixed).
  InkStroked exact;
  for (int i = 0; i <= 533; ++i)
    exact.points.push_back({i * frame, square_point({0, 0}, std::min(1.0, i / 533.0))});
  const auto same = smooth_stroke(exact, options);
  double moved = 0;
  for (std::size_t i = 0; i < exact.points.size(); ++i)
    moved = std::max(moved, (same.points[i].board - exact.points[i].board).norm());
  CHECK(moved < 1.5e-3);  // only where a corner fell between samples
  for (const double s : {0.25, 0.5, 0.75}) {
    double nearest = 1;
    for (const auto& p : same.points) nearest = std::min(nearest, (p.board - square_point({0, 0}, s)).norm());
    CHECK(nearest < 2e-3);
  }
  // Noisy square: smaller mean distance to the square after smoothing, corners still there;
  // plain Gaussian smoothing over the corners (the oracle without corner detection) rounds them.
  std::mt19937 random(5);
  std::normal_distribution<double> normal(0, 0.003);
  InkStroked noisy = exact;
  for (auto& p : noisy.points) p.board += Eigen::Vector2d(normal(random), normal(random));
  const auto smooth = smooth_stroke(noisy, options);
  InkOptionsd no_corners = options;
  no_corners.corner_angle_deg = 180;
  double before = 0, after = 0;
  for (std::size_t i = 0; i < noisy.points.size(); ++i) {
    before += distance_to_square({0, 0}, noisy.points[i].board);
    after += distance_to_square({0, 0}, smooth.points[i].board);
  }
  CHECK(after < 0.6 * before);
  for (const double s : {0.25, 0.5, 0.75}) {
    double kept = 1, round = 1;
    for (const auto& p : smooth.points) kept = std::min(kept, (p.board - square_point({0, 0}, s)).norm());
    for (const auto& p : smooth_stroke(exact, no_corners).points)
      round = std::min(round, (p.board - square_point({0, 0}, s)).norm());
    CHECK(kept < 0.006);
    CHECK(round > 0.003);  // sigma 8 mm over a right angle: the corner moves by about 3.4 mm
  }
  // Times are kept; two points and degenerate input come back unchanged.
  for (std::size_t i = 0; i < noisy.points.size(); ++i) CHECK(smooth.points[i].time == noisy.points[i].time);
  InkStroked two;
  two.points = {{Nanoseconds(0), {0, 0}}, {frame, {1, 1}}};
  CHECK(smooth_stroke(two).points[1].board == Eigen::Vector2d(1, 1));
  InkStroked still;
  for (int i = 0; i < 10; ++i) still.points.push_back({i * frame, {0.5, 0.5}});
  for (const auto& p : smooth_stroke(still).points) CHECK(p.board == Eigen::Vector2d(0.5, 0.5));
}

TEST_CASE("ink: float instantiation", "[ink]") {
  const auto placement_d = tilted_board();
  BoardPlacement<float> placement;
  placement.world_q_board = placement_d.world_q_board.cast<float>();
  placement.world_p_board = placement_d.world_p_board.cast<float>();
  const Session session = make_session(placement_d, 0.003, 0.06, 3);
  std::vector<std::optional<Eigen::Vector3f>> points;
  for (const auto& p : session.world) points.push_back(p->cast<float>());
  const auto strokes = recognize_ink(session.time, points, placement, InkOptionsf{});
  CHECK(strokes.size() == 2);
}
