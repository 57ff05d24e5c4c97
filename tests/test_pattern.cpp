#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <presentpostures/pattern.hpp>
#include <random>
#include <set>
#include <utility>
#include <vector>

using namespace presentpostures;

namespace {

template <class Scalar>
double gap(const Point2<Scalar>& a, const Point2<Scalar>& b) {
  return (a.template cast<double>() - b.template cast<double>()).norm();
}

/// Distances between cyclically consecutive points.
template <class Scalar>
std::vector<double> cyclic_gaps(const std::vector<Point2<Scalar>>& points) {
  std::vector<double> gaps;
  for (std::size_t i = 0; i < points.size(); ++i)
    gaps.push_back(gap(points[i], points[(i + 1) % points.size()]));
  return gaps;
}

template <class Scalar>
bool all_distinct(const std::vector<Point2<Scalar>>& points) {
  std::set<std::pair<Scalar, Scalar>> seen;
  for (const auto& p : points) seen.insert({p.x(), p.y()});
  return seen.size() == points.size();
}

}  // namespace

TEMPLATE_TEST_CASE("rectangle outline: points on the sides, corners included, spacing exact", "[pattern]",
                   float, double) {
  using S = TestType;
  const double eps = std::numeric_limits<S>::epsilon();
  const auto points = rectangle_outline<S>(S(0.5), S(0.5));  // default 1 mm
  REQUIRE(points.size() == 2000);
  CHECK(all_distinct(points));
  for (const auto& p : points) {
    const double x = static_cast<double>(p.x()), y = static_cast<double>(p.y());
    CHECK(std::max(std::abs(x), std::abs(y)) == Approx(0.25).margin(4 * eps));
  }
  for (const double g : cyclic_gaps(points)) CHECK(g == Approx(0.001).margin(8 * eps));
  // The first point of every side is a corner, counter-clockwise from bottom left.
  CHECK(gap(points[0], Point2<S>(S(-0.25), S(-0.25))) == 0);
  CHECK(gap(points[500], Point2<S>(S(0.25), S(-0.25))) == 0);
  CHECK(gap(points[1000], Point2<S>(S(0.25), S(0.25))) == 0);
  CHECK(gap(points[1500], Point2<S>(S(-0.25), S(0.25))) == 0);
  CHECK(points[1].x() > points[0].x());
}

TEST_CASE("rectangle outline: non-dividing spacing gives equal segments no longer than the spacing",
          "[pattern]") {
  // 0.3 / 0.007 = 42.86 -> 43 segments; 0.1 / 0.007 = 14.29 -> 15.
  const auto points = rectangle_outline(0.3, 0.1, 0.007);
  REQUIRE(points.size() == 2 * (43 + 15));
  const auto gaps = cyclic_gaps(points);
  for (std::size_t i = 0; i < gaps.size(); ++i) {
    const bool horizontal = i < 43 || (i >= 58 && i < 101);
    CHECK(gaps[i] == Approx(horizontal ? 0.3 / 43 : 0.1 / 15).margin(1e-15));
    CHECK(gaps[i] <= 0.007);
  }
  // 1.1 / 0.1 is 11.000000000000002 in double: still 11 segments, not 12.
  CHECK(rectangle_outline(1.1, 1.1, 0.1).size() == 44);
  // A spacing larger than the rectangle leaves just the corners.
  CHECK(rectangle_outline(0.1, 0.2, 5.0).size() == 4);
}

TEMPLATE_TEST_CASE("circle outline: points on the circle, equal chords within the spacing", "[pattern]",
                   float, double) {
  using S = TestType;
  const double eps = std::numeric_limits<S>::epsilon();
  const auto points = circle_outline<S>(S(0.5));
  REQUIRE(points.size() == 1571);  // ceil(pi * 0.5 / 0.001)
  CHECK(all_distinct(points));
  for (const auto& p : points)
    CHECK(static_cast<double>(p.template cast<double>().norm()) == Approx(0.25).margin(4 * eps));
  const double chord = 0.5 * std::sin(static_cast<double>(EIGEN_PI) / 1571);
  for (const double g : cyclic_gaps(points)) {
    CHECK(g == Approx(chord).margin(16 * eps));
    CHECK(g <= 0.001 + 16 * eps);
  }
  CHECK(points[0].x() == S(0.25));
  CHECK(points[0].y() == S(0));
  CHECK(points[1].y() > S(0));  // counter-clockwise
  CHECK(circle_outline(0.1, 10.0).size() == 4);
  CHECK(circle_outline(0.1, 0.001).size() == 315);  // ceil(314.159...)
}

TEST_CASE("shape_outline: a rectangle of size s is an s x s square", "[pattern]") {
  CHECK(shape_outline(ShapeKind::rectangle, 0.1, 0.001) == rectangle_outline(0.1, 0.1, 0.001));
  CHECK(shape_outline(ShapeKind::circle, 0.1, 0.002) == circle_outline(0.1, 0.002));
}

TEST_CASE("paper board pattern: sizes, layout, separation", "[pattern]") {
  const auto pattern = paper_board_pattern(0.005);
  REQUIRE(pattern.shapes.size() == board_shape_count);
  const BoardShapeId ids[] = {BoardShapeId::large_rectangle, BoardShapeId::large_circle,
                              BoardShapeId::small_rectangle, BoardShapeId::small_circle};
  for (std::size_t i = 0; i < board_shape_count; ++i) CHECK(pattern.shapes[i].id == ids[i]);
  const auto& large_rectangle = pattern.shape(BoardShapeId::large_rectangle);
  CHECK(large_rectangle.kind == ShapeKind::rectangle);
  CHECK(large_rectangle.size == 0.5);
  CHECK(large_rectangle.board_centre == Eigen::Vector2d(-0.45, 0.0));
  CHECK(pattern.shape(BoardShapeId::small_circle).size == 0.1);
  CHECK(pattern.shape(BoardShapeId::small_circle).kind == ShapeKind::circle);
  CHECK(pattern.shape(BoardShapeId::small_circle).board_centre == Eigen::Vector2d(0.45, 0.5));

  // Each shape's points are its outline moved to its centre.
  for (const auto& shape : pattern.shapes) {
    const auto outline = shape_outline(shape.kind, shape.size, 0.005);
    REQUIRE(outline.size() == shape.board_points.size());
    for (std::size_t i = 0; i < outline.size(); ++i)
      CHECK((shape.board_points[i] - shape.board_centre - outline[i]).norm() < 1e-15);
  }

  // Every two shapes' outlines are at least 0.2 m apart (brute force over the points).
  double closest = std::numeric_limits<double>::infinity();
  for (std::size_t a = 0; a < board_shape_count; ++a)
    for (std::size_t b = a + 1; b < board_shape_count; ++b)
      for (const auto& p : pattern.shapes[a].board_points)
        for (const auto& q : pattern.shapes[b].board_points) closest = std::min(closest, (p - q).norm());
  CHECK(closest >= 0.2 - 1e-12);
  CHECK(closest < 0.21);

  double min_x = 1, max_x = -1, min_y = 1, max_y = -1;
  for (const auto& shape : pattern.shapes)
    for (const auto& p : shape.board_points) {
      min_x = std::min(min_x, p.x()), max_x = std::max(max_x, p.x());
      min_y = std::min(min_y, p.y()), max_y = std::max(max_y, p.y());
    }
  CHECK(min_x == Approx(-0.7));
  CHECK(max_x == Approx(0.7));
  CHECK(min_y == Approx(-0.25));
  CHECK(max_y == Approx(0.55));
  CHECK(std::string(to_string(BoardShapeId::large_circle)) == "large_circle");
  CHECK(std::string(to_string(ShapeKind::rectangle)) == "rectangle");
}

TEMPLATE_TEST_CASE("fit_plane recovers a known plane and minimises the squared distances", "[pattern]", float,
                   double) {
  using S = TestType;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> uniform(-1, 1);
  std::normal_distribution<double> noise(0, 0.01);
  const Eigen::Vector3d normal = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
  const Eigen::Vector3d u = normal.unitOrthogonal(), v = normal.cross(u);
  const Eigen::Vector3d origin(0.2, 1.5, 2.7);
  for (const double sigma : {0.0, 0.01}) {
    std::vector<Point3<S>> points;
    for (int i = 0; i < 500; ++i)
      points.push_back(
          (origin + uniform(rng) * u + uniform(rng) * v + (sigma > 0 ? noise(rng) : 0.0) * normal)
              .template cast<S>());
    const auto fit = fit_plane(points);
    REQUIRE(fit);
    const Eigen::Vector3d fitted = fit->plane.unit_normal.template cast<double>();
    CHECK(fitted.norm() == Approx(1).margin(1e-6));
    CHECK(fitted.z() > 0);  // sign: largest component positive
    const double tolerance = sigma > 0 ? 0.01 : (sizeof(S) == 4 ? 1e-5 : 1e-12);
    CHECK(std::abs(std::abs(fitted.dot(normal)) - 1) < tolerance);
    CHECK(std::abs(fit->plane.signed_distance(origin.cast<S>())) < S(sigma > 0 ? 0.01 : 1e-5));
    if (sigma == 0) CHECK(fit->rms_distance < S(1e-5));
    if (sigma > 0) CHECK(static_cast<double>(fit->rms_distance) == Approx(sigma).epsilon(0.15));
    CHECK(fit->max_abs_distance >= fit->rms_distance);

    // No tilted plane through the centroid does better (the fit is the minimiser).
    const auto objective = [&](const Eigen::Vector3d& n) {
      double sum = 0;
      for (const auto& p : points) {
        const double d = n.dot(p.template cast<double>() - fit->plane.point.template cast<double>());
        sum += d * d;
      }
      return sum;
    };
    const double best = objective(fitted);
    for (int k = 0; k < 20; ++k) {
      const Eigen::Vector3d tilted = (fitted + 0.01 * Eigen::Vector3d::Random()).normalized();
      CHECK(objective(tilted) >= best * (1 - 1e-6));
    }
  }
}

TEST_CASE("fit_plane refuses too few, collinear, identical and non-finite points", "[pattern]") {
  CHECK_FALSE(fit_plane(std::vector<Eigen::Vector3d>{}));
  CHECK_FALSE(fit_plane(std::vector<Eigen::Vector3d>{{0, 0, 0}, {1, 0, 0}}));
  CHECK_FALSE(fit_plane(std::vector<Eigen::Vector3d>{{0, 0, 0}, {1, 1, 1}, {2, 2, 2}, {-3, -3, -3}}));
  CHECK_FALSE(fit_plane(std::vector<Eigen::Vector3d>{{1, 2, 3}, {1, 2, 3}, {1, 2, 3}}));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(fit_plane(std::vector<Eigen::Vector3d>{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {nan, 0, 0}}));
  const auto fit = fit_plane(std::vector<Eigen::Vector3d>{{0, 0, 1}, {1, 0, 1}, {0, 1, 1}});
  REQUIRE(fit);
  CHECK(fit->plane.unit_normal.isApprox(Eigen::Vector3d::UnitZ()));
  CHECK(fit->plane.point.isApprox(Eigen::Vector3d(1.0 / 3, 1.0 / 3, 1)));
  CHECK(fit->rms_distance == Approx(0).margin(1e-15));
}

TEST_CASE("projection onto a plane: foot points lie on the plane, in-plane offsets kept", "[pattern]") {
  const Plane<double> plane{{0, 0, 2}, Eigen::Vector3d(0, 0.6, 0.8)};
  const std::vector<Eigen::Vector3d> points{{1, 2, 3}, {-1, 0.5, 2}, {0, 0, 2}};
  const auto projected = project_onto_plane(points, plane);
  REQUIRE(projected.size() == 3);
  for (std::size_t i = 0; i < 3; ++i) {
    CHECK(plane.signed_distance(projected[i]) == Approx(0).margin(1e-15));
    // The removed part is along the normal.
    CHECK((points[i] - projected[i]).cross(plane.unit_normal).norm() < 1e-15);
  }
  CHECK(plane.signed_distance({1, 2, 3}) == Approx(0.6 * 2 + 0.8 * 1));
  CHECK(oriented_towards(plane, Eigen::Vector3d(0, 0, -1))
            .unit_normal.isApprox(Eigen::Vector3d(0, -0.6, -0.8)));
  CHECK(oriented_towards(plane, Eigen::Vector3d(0, 0, 1)).unit_normal.isApprox(plane.unit_normal));
}

TEST_CASE("board placement: identity is the world z = 0 plane; round trips through the world", "[pattern]") {
  const BoardPlacement<double> identity;
  CHECK(identity.board_from_world({0.3, -0.2, 0.15}) == Eigen::Vector2d(0.3, -0.2));
  CHECK(identity.height_above_board({0.3, -0.2, 0.15}) == 0.15);
  CHECK(identity.world_from_board({0.3, -0.2}) == Eigen::Vector3d(0.3, -0.2, 0));
  CHECK(identity.plane().unit_normal == Eigen::Vector3d::UnitZ());

  // A board on a wall facing world +x (the room), 1 m in front of the origin.
  BoardPlacement<double> wall;
  wall.world_q_board =
      Eigen::Quaterniond(Eigen::AngleAxisd(static_cast<double>(EIGEN_PI) / 2, Eigen::Vector3d::UnitY()));
  wall.world_p_board = {-1, 1.2, 0};
  CHECK(wall.plane().unit_normal.isApprox(Eigen::Vector3d::UnitX()));
  const Eigen::Vector2d board_p(0.4, -0.1);
  const Eigen::Vector3d world_on_board = wall.world_from_board(board_p);
  CHECK(world_on_board.isApprox(Eigen::Vector3d(-1, 1.1, -0.4)));  // board +x is world -z
  const Eigen::Vector3d wrist = world_on_board + 0.12 * Eigen::Vector3d::UnitX();
  CHECK(wall.board_from_world(wrist).isApprox(board_p));
  CHECK(wall.height_above_board(wrist) == Approx(0.12));
  const auto board_points = board_from_world(std::vector<Eigen::Vector3d>{wrist, world_on_board}, wall);
  REQUIRE(board_points.size() == 2);
  CHECK(board_points[1].isApprox(board_p));
}

TEST_CASE("board placement on a plane: axes from world up and the room side", "[pattern]") {
  // The wall of the previous test, given only as a plane with the wrong-way normal.
  const Plane<double> plane{{-1, 0, 0}, -Eigen::Vector3d::UnitX()};
  const auto placement = board_placement_on_plane(plane, Eigen::Vector3d(0, 1, 0), Eigen::Vector3d(1, 0, 0),
                                                  Eigen::Vector3d(0, 1.2, 0));
  REQUIRE(placement);
  const Eigen::Matrix3d r = placement->world_q_board.toRotationMatrix();
  CHECK(r.col(0).isApprox(Eigen::Vector3d(0, 0, -1)));
  CHECK(r.col(1).isApprox(Eigen::Vector3d(0, 1, 0)));
  CHECK(r.col(2).isApprox(Eigen::Vector3d(1, 0, 0)));
  CHECK(r.determinant() == Approx(1));
  CHECK(placement->world_p_board.isApprox(Eigen::Vector3d(-1, 1.2, 0)));

  // A tilted world up is projected into the plane.
  const auto tilted = board_placement_on_plane(Plane<double>{}, Eigen::Vector3d(0, 1, 0.5),
                                               Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0, 0, 3));
  REQUIRE(tilted);
  CHECK(tilted->world_q_board.isApprox(Eigen::Quaterniond::Identity()));
  CHECK(tilted->world_p_board.isApprox(Eigen::Vector3d::Zero()));

  CHECK_FALSE(board_placement_on_plane(Plane<double>{}, Eigen::Vector3d(0, 0, 2), Eigen::Vector3d(0, 0, 1),
                                       Eigen::Vector3d(0, 0, 0)));
  CHECK_FALSE(board_placement_on_plane(Plane<double>{}, Eigen::Vector3d(0, 1, 0), Eigen::Vector3d(1, 0, 0),
                                       Eigen::Vector3d(0, 0, 0)));
  CHECK_FALSE(board_placement_on_plane(Plane<double>{}, Eigen::Vector3d(0, 1, 0), Eigen::Vector3d(0, 0, 1),
                                       Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 0, 0)));
}
