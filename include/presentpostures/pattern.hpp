#pragma once

/// Ground-truth patterns for the paper's evaluation (Sec. IV, Fig. 4) and
/// the board geometry that maps a 3-D wrist trace onto them.
///
/// Shapes are outlines quantised into points (the paper's "quantized ground
/// truth points"), in 2-D shape coordinates centred on the shape: +x right,
/// +y up, metres. The metrics that compare a trace with them live in
/// metrics.hpp (which needs nanoflann); this header needs Eigen only.
///
/// Board frame: a right-handed frame on the writing surface, origin at the
/// centre of the pattern's large-shape row (see paper_board_pattern), +x along
/// the board to the right, +y along the board upwards, +z the board normal
/// pointing out of the writing surface into the room (towards the presenter
/// and the viewer). Board coordinates of a point on the board are its (x, y).
/// BoardPlacement maps board to world (world is OpenGL style: +x right, +y
/// up, +z towards the viewer); the identity placement puts the board in the
/// world's z = 0 plane facing +z, board axes equal to world axes.

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <presentpostures/error.hpp>
#include <type_traits>
#include <vector>

namespace presentpostures {

template <class Scalar>
using Point2 = Eigen::Matrix<Scalar, 2, 1>;
template <class Scalar>
using Point3 = Eigen::Matrix<Scalar, 3, 1>;

enum class ShapeKind { rectangle, circle };

inline const char* to_string(ShapeKind kind) { return kind == ShapeKind::rectangle ? "rectangle" : "circle"; }

/// The most points one outline may have (a guard against absurd spacings).
inline constexpr std::size_t max_outline_points = 100'000'000;

namespace detail {
/// Number of equal segments of length <= spacing that cover `length`; a
/// ratio within 1e-9 of an integer counts as that integer, so 0.5 m at 1 mm
/// gives 500 segments and not 501 because of rounding in length / spacing.
inline std::size_t segment_count(double length, double spacing) {
  const double ratio = length / spacing;
  return std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(ratio - 1e-9)));
}

inline bool valid_outline_request(double length, double spacing) {
  return std::isfinite(length) && std::isfinite(spacing) && length > 0 && spacing > 0 &&
         length / spacing <= static_cast<double>(max_outline_points) / 4;
}
}  // namespace detail

/// Outline of a width x height rectangle centred on the origin, sides along
/// the axes. Each side is split into the fewest equal segments of length
/// <= spacing, so the corners are points and the spacing along the outline is
/// exactly width / ceil(width / spacing) on the horizontal sides (and likewise
/// for the vertical ones). Points run counter-clockwise from the bottom-left
/// corner; no point is repeated. Count: 2 * (ceil(w / s) + ceil(h / s)).
/// Precondition: width, height, spacing finite and > 0, and at most
/// max_outline_points / 4 segments per side. Coordinates are computed in
/// double and rounded once to Scalar.
template <class Scalar>
std::vector<Point2<Scalar>> rectangle_outline(Scalar width, Scalar height, Scalar spacing = Scalar(0.001)) {
  static_assert(std::is_floating_point_v<Scalar>, "Scalar must be a floating-point type");
  const double w = static_cast<double>(width), h = static_cast<double>(height);
  const double s = static_cast<double>(spacing);
  PRESENTPOSTURES_ASSERT(
      detail::valid_outline_request(w, s) && detail::valid_outline_request(h, s),
      "rectangle_outline: sizes and spacing must be finite, > 0, and give a bounded count");
  const Eigen::Vector2d corners[4] = {{-w / 2, -h / 2}, {w / 2, -h / 2}, {w / 2, h / 2}, {-w / 2, h / 2}};
  const std::size_t segments[4] = {detail::segment_count(w, s), detail::segment_count(h, s),
                                   detail::segment_count(w, s), detail::segment_count(h, s)};
  std::vector<Point2<Scalar>> points;
  points.reserve(segments[0] + segments[1] + segments[2] + segments[3]);
  for (int side = 0; side < 4; ++side) {
    const Eigen::Vector2d& from = corners[side];
    const Eigen::Vector2d& to = corners[(side + 1) % 4];
    for (std::size_t j = 0; j < segments[side]; ++j) {
      const double t = static_cast<double>(j) / static_cast<double>(segments[side]);
      points.push_back((from + t * (to - from)).cast<Scalar>());
    }
  }
  return points;
}

/// Outline of a circle of the given diameter centred on the origin: n points
/// at equal angles 2*pi*j/n, counter-clockwise from (r, 0), with n the fewest
/// such that the arc length between neighbours is <= spacing (at least 4).
/// Neighbouring points are then a chord 2 r sin(pi / n) <= spacing apart.
/// Precondition as for rectangle_outline (the circumference counts as one side).
template <class Scalar>
std::vector<Point2<Scalar>> circle_outline(Scalar diameter, Scalar spacing = Scalar(0.001)) {
  static_assert(std::is_floating_point_v<Scalar>, "Scalar must be a floating-point type");
  const double pi = static_cast<double>(EIGEN_PI);
  const double d = static_cast<double>(diameter), s = static_cast<double>(spacing);
  PRESENTPOSTURES_ASSERT(
      detail::valid_outline_request(pi * d, s),
      "circle_outline: diameter and spacing must be finite, > 0, and give a bounded count");
  const std::size_t n = std::max<std::size_t>(4, detail::segment_count(pi * d, s));
  std::vector<Point2<Scalar>> points;
  points.reserve(n);
  for (std::size_t j = 0; j < n; ++j) {
    const double angle = 2 * pi * static_cast<double>(j) / static_cast<double>(n);
    points.push_back(Eigen::Vector2d(d / 2 * std::cos(angle), d / 2 * std::sin(angle)).cast<Scalar>());
  }
  return points;
}

/// A shape of the paper's pattern: a rectangle of `size` is a size x size
/// square (the paper gives one "diameter" for rectangle and circle alike; we
/// read it as the square's side), a circle of `size` has diameter `size`.
template <class Scalar>
std::vector<Point2<Scalar>> shape_outline(ShapeKind kind, Scalar size, Scalar spacing = Scalar(0.001)) {
  return kind == ShapeKind::rectangle ? rectangle_outline(size, size, spacing)
                                      : circle_outline(size, spacing);
}

// ---------------------------------------------------------------------------
// The paper's board pattern (Fig. 4)

/// A shape's id: the paper's four, and past them any other shape a board
/// lists (pipeline::SessionEvents numbers the names a session uses from
/// board_shape_count on, in order of first use, and keeps the names).
enum class BoardShapeId : std::uint32_t { large_rectangle, large_circle, small_rectangle, small_circle };

/// The paper's shape ids (the named BoardShapeId values).
inline constexpr std::size_t board_shape_count = 4;

inline const char* to_string(BoardShapeId id) {
  switch (id) {
    case BoardShapeId::large_rectangle: return "large_rectangle";
    case BoardShapeId::large_circle: return "large_circle";
    case BoardShapeId::small_rectangle: return "small_rectangle";
    case BoardShapeId::small_circle: return "small_circle";
  }
  return "unknown";  // a board's own shape: its name is SessionEvents::shape_name
}

template <class Scalar>
struct BoardShape {
  BoardShapeId id;
  ShapeKind kind;
  Scalar size;                               ///< side (rectangle) or diameter (circle), metres
  Point2<Scalar> board_centre;               ///< centre in board coordinates
  std::vector<Point2<Scalar>> board_points;  ///< quantised outline in board coordinates
};

template <class Scalar>
struct BoardPattern {
  std::vector<BoardShape<Scalar>> shapes;  ///< any number, each id once, in the board's order

  /// The shape with this id; it must be in the pattern.
  const BoardShape<Scalar>& shape(BoardShapeId id) const {
    for (const auto& s : shapes)
      if (s.id == id) return s;
    PRESENTPOSTURES_ASSERT(false, "BoardPattern::shape: shape not in the pattern");
    return shapes.front();
  }
};

/// The paper's pattern: a large (0.5 m) and a small (0.1 m) square and
/// circle. The paper does not give the placement; ours, in board
/// coordinates (metres, centres):
///
///   small rectangle (-0.45, 0.50)        small circle (0.45, 0.50)
///   large rectangle (-0.45, 0.00)        large circle (0.45, 0.00)
///
/// i.e. the large shapes side by side, each small shape centred above its
/// large one. Every two shapes are at least 0.2 m apart (outline to
/// outline: 0.4 m between the large ones, 0.2 m between a small one and the
/// large one below it), about four times the paper's mean shape fit, so that
/// a trace point is nearest to the shape it was drawn for. The pattern spans
/// x in [-0.7, 0.7], y in [-0.25, 0.55]. Outlines are quantised at `spacing`.
template <class Scalar>
BoardPattern<Scalar> paper_board_pattern(Scalar spacing = Scalar(0.001)) {
  struct Layout {
    BoardShapeId id;
    ShapeKind kind;
    double size, x, y;
  };
  constexpr Layout layout[board_shape_count] = {
      {BoardShapeId::large_rectangle, ShapeKind::rectangle, 0.5, -0.45, 0.0},
      {BoardShapeId::large_circle, ShapeKind::circle, 0.5, 0.45, 0.0},
      {BoardShapeId::small_rectangle, ShapeKind::rectangle, 0.1, -0.45, 0.5},
      {BoardShapeId::small_circle, ShapeKind::circle, 0.1, 0.45, 0.5},
  };
  BoardPattern<Scalar> pattern;
  for (const Layout& entry : layout) {
    BoardShape<Scalar> shape{entry.id,
                             entry.kind,
                             static_cast<Scalar>(entry.size),
                             Point2<Scalar>(static_cast<Scalar>(entry.x), static_cast<Scalar>(entry.y)),
                             {}};
    shape.board_points = shape_outline(entry.kind, shape.size, spacing);
    for (auto& point : shape.board_points) point += shape.board_centre;
    pattern.shapes.push_back(std::move(shape));
  }
  return pattern;
}

// ---------------------------------------------------------------------------
// Planes, projection, board placement

/// The plane through `point` with unit normal `unit_normal`.
template <class Scalar>
struct Plane {
  Point3<Scalar> point = Point3<Scalar>::Zero();
  Point3<Scalar> unit_normal = Point3<Scalar>::UnitZ();

  /// Signed distance of p from the plane, positive on the normal's side.
  Scalar signed_distance(const Point3<Scalar>& p) const { return unit_normal.dot(p - point); }
  /// The orthogonal projection of p onto the plane (its foot point).
  Point3<Scalar> project(const Point3<Scalar>& p) const { return p - signed_distance(p) * unit_normal; }
};

template <class Scalar>
struct PlaneFit {
  Plane<Scalar> plane;
  Scalar rms_distance;      ///< root mean square orthogonal distance of the points
  Scalar max_abs_distance;  ///< largest orthogonal distance of a point
};

/// Total least squares plane: minimises the sum of squared orthogonal
/// distances. It passes through the centroid c; its normal is the
/// eigenvector of the smallest eigenvalue of the scatter matrix
/// sum (p - c)(p - c)^T. The normal's sign is chosen so that its largest
/// component is positive (orient it with oriented_towards when the side
/// matters). Returns nullopt for fewer than 3 points, non-finite points,
/// or points that do not span a plane (all on one line within rounding:
/// the middle eigenvalue <= 1e-12 times the largest, in double).
/// Computed in double whatever Scalar is.
template <class Scalar>
std::optional<PlaneFit<Scalar>> fit_plane(const std::vector<Point3<Scalar>>& points) {
  if (points.size() < 3) return std::nullopt;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : points) {
    if (!p.allFinite()) return std::nullopt;
    centroid += p.template cast<double>();
  }
  centroid /= static_cast<double>(points.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& p : points) {
    const Eigen::Vector3d r = p.template cast<double>() - centroid;
    scatter += r * r.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(scatter);
  if (solver.info() != Eigen::Success) return std::nullopt;
  const Eigen::Vector3d eigenvalues = solver.eigenvalues();  // ascending
  if (!(eigenvalues(2) > 0) || eigenvalues(1) <= 1e-12 * eigenvalues(2)) return std::nullopt;
  Eigen::Vector3d normal = solver.eigenvectors().col(0).normalized();
  Eigen::Index largest = 0;
  normal.cwiseAbs().maxCoeff(&largest);
  if (normal(largest) < 0) normal = -normal;
  double sum_squares = 0, max_abs = 0;
  for (const auto& p : points) {
    const double distance = normal.dot(p.template cast<double>() - centroid);
    sum_squares += distance * distance;
    max_abs = std::max(max_abs, std::abs(distance));
  }
  PlaneFit<Scalar> fit{{centroid.cast<Scalar>(), normal.cast<Scalar>()},
                       static_cast<Scalar>(std::sqrt(sum_squares / static_cast<double>(points.size()))),
                       static_cast<Scalar>(max_abs)};
  return fit;
}

/// The same plane with its normal flipped, if needed, so that it points
/// to the side of `direction` (normal . direction >= 0).
template <class Scalar>
Plane<Scalar> oriented_towards(Plane<Scalar> plane, const Point3<Scalar>& direction) {
  if (plane.unit_normal.dot(direction) < 0) plane.unit_normal = -plane.unit_normal;
  return plane;
}

/// Orthogonal projection of every point onto the plane (3-D foot points).
template <class Scalar>
std::vector<Point3<Scalar>> project_onto_plane(const std::vector<Point3<Scalar>>& points,
                                               const Plane<Scalar>& plane) {
  std::vector<Point3<Scalar>> projected;
  projected.reserve(points.size());
  for (const auto& p : points) projected.push_back(plane.project(p));
  return projected;
}

/// Where the board is in the world: world_p = world_q_board * board_p + world_p_board,
/// with board_p = (x, y, height above the board). See the file comment for
/// the board frame.
template <class Scalar>
struct BoardPlacement {
  Eigen::Quaternion<Scalar> world_q_board = Eigen::Quaternion<Scalar>::Identity();  ///< unit
  Point3<Scalar> world_p_board = Point3<Scalar>::Zero();  ///< board origin in the world

  /// The board plane in the world, its normal pointing into the room.
  Plane<Scalar> plane() const { return {world_p_board, world_q_board * Point3<Scalar>::UnitZ()}; }

  /// World position of a point on the board at board coordinates (x, y).
  Point3<Scalar> world_from_board(const Point2<Scalar>& board_xy) const {
    return world_q_board * Point3<Scalar>(board_xy.x(), board_xy.y(), Scalar(0)) + world_p_board;
  }

  /// Board coordinates of the orthogonal projection of a world point onto
  /// the board plane (the out-of-plane part is dropped; see height_above_board).
  Point2<Scalar> board_from_world(const Point3<Scalar>& world_p) const {
    return (world_q_board.conjugate() * (world_p - world_p_board)).template head<2>();
  }

  /// Signed distance of a world point from the board plane, positive in the room.
  Scalar height_above_board(const Point3<Scalar>& world_p) const {
    return (world_q_board.conjugate() * (world_p - world_p_board)).z();
  }
};

/// Board coordinates of every trace point (orthogonal projection onto the board plane).
template <class Scalar>
std::vector<Point2<Scalar>> board_from_world(const std::vector<Point3<Scalar>>& world_points,
                                             const BoardPlacement<Scalar>& placement) {
  std::vector<Point2<Scalar>> board_points;
  board_points.reserve(world_points.size());
  for (const auto& p : world_points) board_points.push_back(placement.board_from_world(p));
  return board_points;
}

/// A placement on a given (for example fitted) plane. A plane fixes only
/// the board's normal; the in-plane axes come from `world_up`: board +y is
/// world_up projected onto the plane, board +x = y x normal (right-handed).
/// The normal is first oriented towards `world_into_room` (the side the
/// presenter stands on), since flipping it would mirror board x. The origin
/// is the projection of `world_origin_hint` onto the plane. Returns nullopt
/// if world_up is (within 1e-6 rad) parallel to the normal, or
/// world_into_room is perpendicular to it, or any input is not finite.
template <class Scalar>
std::optional<BoardPlacement<Scalar>> board_placement_on_plane(const Plane<Scalar>& plane,
                                                               const Point3<Scalar>& world_up,
                                                               const Point3<Scalar>& world_into_room,
                                                               const Point3<Scalar>& world_origin_hint) {
  const Eigen::Vector3d n0 = plane.unit_normal.template cast<double>();
  const Eigen::Vector3d up = world_up.template cast<double>();
  const Eigen::Vector3d room = world_into_room.template cast<double>();
  if (!n0.allFinite() || !up.allFinite() || !room.allFinite() || !plane.point.allFinite() ||
      !world_origin_hint.allFinite() || !(n0.norm() > 0))
    return std::nullopt;
  const double side = n0.normalized().dot(room);
  if (!(std::abs(side) > 1e-12 * room.norm())) return std::nullopt;
  const Eigen::Vector3d normal = side > 0 ? n0.normalized() : Eigen::Vector3d(-n0.normalized());
  const Eigen::Vector3d in_plane_up = up - up.dot(normal) * normal;
  if (!(in_plane_up.norm() > 1e-6 * up.norm())) return std::nullopt;
  Eigen::Matrix3d world_r_board;
  world_r_board.col(1) = in_plane_up.normalized();
  world_r_board.col(2) = normal;
  world_r_board.col(0) = world_r_board.col(1).cross(normal);
  const Plane<Scalar> oriented{plane.point, normal.cast<Scalar>()};
  BoardPlacement<Scalar> placement;
  placement.world_q_board = Eigen::Quaterniond(world_r_board).normalized().cast<Scalar>();
  placement.world_p_board = oriented.project(world_origin_hint);
  return placement;
}

using BoardShaped = BoardShape<double>;
using BoardShapef = BoardShape<float>;
using BoardPatternd = BoardPattern<double>;
using BoardPatternf = BoardPattern<float>;
using Planed = Plane<double>;
using Planef = Plane<float>;
using PlaneFitd = PlaneFit<double>;
using PlaneFitf = PlaneFit<float>;
using BoardPlacementd = BoardPlacement<double>;
using BoardPlacementf = BoardPlacement<float>;

}  // namespace presentpostures
