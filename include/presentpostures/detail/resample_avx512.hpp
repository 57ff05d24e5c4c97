#pragma once

/// AVX-512 staging and output for resample_channel, a vector of frames at a
/// time (eight double or sixteen float frames): the bracket search, the
/// gathering of each frame's two samples into the kernel's
/// structure-of-arrays block, and the hemisphere pass with its stores. The
/// scalar code in resample.hpp does this one frame at a time; measurements
/// are in README "Clocks and resampling".
///
/// Compiled only with AVX-512 F, DQ and VL (PRESENTPOSTURES_NATIVE on such a
/// CPU). Every function here either does exactly what the scalar code would
/// have done, bit for bit (same staged inputs, same kernel, same signs), or
/// leaves the frames it did not do untouched (it returns false, or how many
/// frames it did) so that the caller does them the scalar way.

#if defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512VL__)
#define PRESENTPOSTURES_RESAMPLE_AVX512 1

#include <immintrin.h>

#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <presentpostures/detail/slerp_kernel.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/time.hpp>
#include <type_traits>

// GCC 12 warns inside its own AVX-512 intrinsics (_mm512_undefined_*, GCC
// bug 105593), as in slerp_kernel.hpp.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

namespace presentpostures::detail::avx512 {

/// Frames per group: one int64 vector of frame times.
constexpr int group = 8;
/// Sample times one group may span (two int64 vectors); a group needing
/// more (input much denser than the grid) goes the scalar way.
constexpr int window = 16;

/// 8x8 transpose of doubles: rows[i] in, columns out in place.
inline void transpose8(__m512d (&m)[8]) {
  const __m512i low_pairs = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13);
  const __m512i high_pairs = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
  __m512d t[8], u[8];
  for (int i = 0; i < 4; ++i) {
    t[2 * i] = _mm512_unpacklo_pd(m[2 * i], m[2 * i + 1]);
    t[2 * i + 1] = _mm512_unpackhi_pd(m[2 * i], m[2 * i + 1]);
  }
  // u[0]: column 0 of rows 0-3 | column 4 of rows 0-3; u[1]: columns 2 | 6;
  // u[2]: 1 | 5; u[3]: 3 | 7; u[4..7] the same for rows 4-7.
  for (int h = 0; h < 2; ++h) {
    u[4 * h + 0] = _mm512_permutex2var_pd(t[4 * h + 0], low_pairs, t[4 * h + 2]);
    u[4 * h + 1] = _mm512_permutex2var_pd(t[4 * h + 0], high_pairs, t[4 * h + 2]);
    u[4 * h + 2] = _mm512_permutex2var_pd(t[4 * h + 1], low_pairs, t[4 * h + 3]);
    u[4 * h + 3] = _mm512_permutex2var_pd(t[4 * h + 1], high_pairs, t[4 * h + 3]);
  }
  constexpr int column_of_u[4][2] = {{0, 4}, {2, 6}, {1, 5}, {3, 7}};
  for (int k = 0; k < 4; ++k) {
    m[column_of_u[k][0]] = _mm512_shuffle_f64x2(u[k], u[k + 4], _MM_SHUFFLE(1, 0, 1, 0));
    m[column_of_u[k][1]] = _mm512_shuffle_f64x2(u[k], u[k + 4], _MM_SHUFFLE(3, 2, 3, 2));
  }
}

/// Two 8x8 transposes of floats at once: row i holds row i of the first
/// matrix in its low half and of the second in its high half; column k comes
/// out the same way.
inline void transpose8_pairs(__m512 (&m)[8]) {
  __m512 t[8], u[8];
  for (int i = 0; i < 4; ++i) {
    t[2 * i] = _mm512_unpacklo_ps(m[2 * i], m[2 * i + 1]);
    t[2 * i + 1] = _mm512_unpackhi_ps(m[2 * i], m[2 * i + 1]);
  }
  // Per 256-bit half, u[4h + k]: column k | column k + 4 of rows 4h..4h+3.
  for (int h = 0; h < 2; ++h) {
    u[4 * h + 0] = _mm512_shuffle_ps(t[4 * h + 0], t[4 * h + 2], _MM_SHUFFLE(1, 0, 1, 0));
    u[4 * h + 1] = _mm512_shuffle_ps(t[4 * h + 0], t[4 * h + 2], _MM_SHUFFLE(3, 2, 3, 2));
    u[4 * h + 2] = _mm512_shuffle_ps(t[4 * h + 1], t[4 * h + 3], _MM_SHUFFLE(1, 0, 1, 0));
    u[4 * h + 3] = _mm512_shuffle_ps(t[4 * h + 1], t[4 * h + 3], _MM_SHUFFLE(3, 2, 3, 2));
  }
  // The 128-bit lanes of each half: (u_k lane 0, u_k+4 lane 0) and (lane 1, lane 1).
  const __m512i first = _mm512_setr_epi32(0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27);
  const __m512i second = _mm512_setr_epi32(4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31);
  for (int k = 0; k < 4; ++k) {
    m[k] = _mm512_permutex2var_ps(u[k], first, u[k + 4]);
    m[k + 4] = _mm512_permutex2var_ps(u[k], second, u[k + 4]);
  }
}

/// The brackets of eight frames.
struct GroupBrackets {
  __m512i numerator;                             ///< t - t0
  __m512i span;                                  ///< t1 - t0
  alignas(64) std::int64_t first_sample[group];  ///< index of each frame's earlier sample
};

/// The brackets of the frames with times t (eight int64; the last also as
/// last_time), as resample_channel's scalar walk finds them. n is the first
/// sample with time > the previous frame's time (times[n - 1] <= t[0],
/// n >= 1); on success it is the last frame's bracket end. False, with n
/// unchanged, when the brackets do not fit in the window of samples from
/// n - 1.
EIGEN_ALWAYS_INLINE bool find_brackets(__m512i t, std::int64_t last_time, const Nanoseconds* times,
                                       std::size_t sample_count, std::size_t& n, GroupBrackets& found) {
  const std::size_t base = n - 1;
  if (base + window > sample_count) return false;
  const __m512i window_low = _mm512_loadu_si512(static_cast<const void*>(times + base));
  const __m512i window_high = _mm512_loadu_si512(static_cast<const void*>(times + base + 8));
  // The next group's window starts from the last frame's bracket: counted by
  // one popcount, so that the chain from group to group stays short.
  const __m512i last = _mm512_set1_epi64(last_time);
  const unsigned last_count = static_cast<unsigned>(__builtin_popcount(_mm512_kunpackb(
      _mm512_cmple_epi64_mask(window_high, last), _mm512_cmple_epi64_mask(window_low, last))));
  if (last_count == window) return false;
  // Samples of the window at or before each frame time (times[base] always
  // is), counted in four independent sums.
  const __m512i one = _mm512_set1_epi64(1);
  __m512i partial[4] = {one, _mm512_setzero_si512(), _mm512_setzero_si512(), _mm512_setzero_si512()};
  for (int j = 1; j < window; ++j) {
    const __mmask8 counted =
        _mm512_cmpge_epi64_mask(t, _mm512_set1_epi64(times[base + static_cast<std::size_t>(j)].count()));
    partial[j % 4] = _mm512_mask_add_epi64(partial[j % 4], counted, partial[j % 4], one);
  }
  const __m512i at_or_before =
      _mm512_add_epi64(_mm512_add_epi64(partial[0], partial[1]), _mm512_add_epi64(partial[2], partial[3]));
  const __m512i last_at_or_before = _mm512_sub_epi64(at_or_before, one);
  const __m512i t0 = _mm512_permutex2var_epi64(window_low, last_at_or_before, window_high);
  const __m512i t1 = _mm512_permutex2var_epi64(window_low, at_or_before, window_high);
  found.numerator = _mm512_sub_epi64(t, t0);
  found.span = _mm512_sub_epi64(t1, t0);
  PRESENTPOSTURES_ASSERT(_mm512_cmple_epi64_mask(found.span, _mm512_setzero_si512()) == 0,
                         "resample_channel: sample times must increase");
  _mm512_store_si512(found.first_sample,
                     _mm512_add_epi64(last_at_or_before, _mm512_set1_epi64(static_cast<std::int64_t>(base))));
  n = base + last_count;
  return true;
}

/// t_numerator, t_denominator and kinds (bit 0: exactly at a sample, bit 1:
/// bracket longer than max_gap) of eight frames from `lane` on.
template <class Scalar>
EIGEN_ALWAYS_INLINE void stage_times(const GroupBrackets& found, std::int64_t max_gap,
                                     SlerpBlock<Scalar>& block, int lane, std::uint8_t* kind) {
  if constexpr (std::is_same_v<Scalar, double>) {
    _mm512_storeu_pd(block.t_numerator.data() + lane, _mm512_cvtepi64_pd(found.numerator));
    _mm512_storeu_pd(block.t_denominator.data() + lane, _mm512_cvtepi64_pd(found.span));
  } else {
    _mm256_storeu_ps(block.t_numerator.data() + lane, _mm512_cvtepi64_ps(found.numerator));
    _mm256_storeu_ps(block.t_denominator.data() + lane, _mm512_cvtepi64_ps(found.span));
  }
  const __mmask8 exact = _mm512_cmpeq_epi64_mask(found.numerator, _mm512_setzero_si512());
  const __mmask8 too_far = _mm512_cmpgt_epi64_mask(found.span, _mm512_set1_epi64(max_gap));
  const __m512i kinds = _mm512_or_si512(_mm512_maskz_mov_epi64(exact, _mm512_set1_epi64(1)),
                                        _mm512_maskz_mov_epi64(too_far, _mm512_set1_epi64(2)));
  _mm_storel_epi64(reinterpret_cast<__m128i*>(kind), _mm512_cvtepi64_epi8(kinds));
}

/// The SoA input columns of a block in Eigen's storage order (x, y, z, w) of a then b.
template <class Scalar>
std::array<Scalar*, 8> input_columns(SlerpBlock<Scalar>& block) {
  return {block.ax.data(), block.ay.data(), block.az.data(), block.aw.data(),
          block.bx.data(), block.by.data(), block.bz.data(), block.bw.data()};
}

/// Stages eight frames (double) or sixteen (float) from `lane` on into
/// block and kind, as set_lane and resample_channel's scalar walk would
/// (see find_brackets for n). Returns the number of frames staged, the first
/// ones of the group: 0, or for float also 8, when the rest do not fit.
EIGEN_ALWAYS_INLINE int stage_frames(__m512i t, std::int64_t last_time, const Nanoseconds* times,
                                     const Eigen::Quaternion<double>* samples, std::size_t sample_count,
                                     std::size_t& n, std::int64_t max_gap, SlerpBlock<double>& block,
                                     int lane, std::uint8_t* kind) {
  GroupBrackets found;
  if (!find_brackets(t, last_time, times, sample_count, n, found)) return 0;
  // One row per frame: its two samples, a then b.
  __m512d rows[group];
  for (int i = 0; i < group; ++i)
    rows[i] = _mm512_loadu_pd(samples[static_cast<std::size_t>(found.first_sample[i])].coeffs().data());
  transpose8(rows);
  const auto columns = input_columns(block);
  for (std::size_t k = 0; k < 8; ++k) _mm512_storeu_pd(columns[k] + lane, rows[k]);
  stage_times(found, max_gap, block, lane, kind);
  return group;
}

/// Sixteen float frames as two groups of eight (two int64 time vectors):
/// frames i and i + 8 share a row, so the transpose runs on full vectors.
/// When only the first group fits, its eight frames are staged alone.
EIGEN_ALWAYS_INLINE int stage_frames(const __m512i (&t)[2], const std::int64_t (&last_time)[2],
                                     const Nanoseconds* times, const Eigen::Quaternion<float>* samples,
                                     std::size_t sample_count, std::size_t& n, std::int64_t max_gap,
                                     SlerpBlock<float>& block, int lane, std::uint8_t* kind) {
  GroupBrackets found[2];
  if (!find_brackets(t[0], last_time[0], times, sample_count, n, found[0])) return 0;
  const bool both = find_brackets(t[1], last_time[1], times, sample_count, n, found[1]);
  const auto row = [&](int g, int i) {
    return _mm256_loadu_ps(samples[static_cast<std::size_t>(found[g].first_sample[i])].coeffs().data());
  };
  __m512 rows[group];
  for (int i = 0; i < group; ++i)
    rows[i] = both ? _mm512_insertf32x8(_mm512_castps256_ps512(row(0, i)), row(1, i), 1)
                   : _mm512_zextps256_ps512(row(0, i));
  transpose8_pairs(rows);
  const auto columns = input_columns(block);
  for (std::size_t k = 0; k < 8; ++k) {
    if (both)
      _mm512_storeu_ps(columns[k] + lane, rows[k]);
    else
      _mm256_storeu_ps(columns[k] + lane, _mm512_castps512_ps256(rows[k]));
  }
  stage_times(found[0], max_gap, block, lane, kind);
  if (!both) return group;
  stage_times(found[1], max_gap, block, lane + group, kind + group);
  return 2 * group;
}

/// One vector of frames of one Scalar (eight doubles or sixteen floats) and
/// the operations the output pass needs.
template <class Scalar>
struct Lanes;

template <>
struct Lanes<double> {
  static constexpr int frames = 8;
  using Vector = __m512d;
  using Mask = __mmask8;
  static Vector load(const double* from) { return _mm512_loadu_pd(from); }
  static Vector broadcast(double x) { return _mm512_set1_pd(x); }
  static void store(double* to, Vector v) { _mm512_storeu_pd(to, v); }
  /// Bit i of the result: kind[i] & bit.
  static Mask kind_bits(const std::uint8_t* kind, std::uint8_t bit) {
    const __m512i kinds = _mm512_cvtepu8_epi64(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(kind)));
    return _mm512_test_epi64_mask(kinds, _mm512_set1_epi64(bit));
  }
  static Vector blend(Mask take_second, Vector first, Vector second) {
    return _mm512_mask_blend_pd(take_second, first, second);
  }
  /// (previous's last lane, v[0], ..., v[6]): each lane's predecessor.
  static Vector shift_in(Vector v, Vector previous) {
    return _mm512_permutex2var_pd(v, _mm512_setr_epi64(15, 0, 1, 2, 3, 4, 5, 6), previous);
  }
  static Vector multiply_add(Vector a, Vector b, Vector c) { return _mm512_fmadd_pd(a, b, c); }
  static Vector multiply(Vector a, Vector b) { return _mm512_mul_pd(a, b); }
  static Mask negative(Vector v) { return _mm512_cmp_pd_mask(v, _mm512_setzero_pd(), _CMP_LT_OQ); }
  static Mask near_zero(Vector v, double bound) {
    return _mm512_cmp_pd_mask(_mm512_abs_pd(v), _mm512_set1_pd(bound), _CMP_LT_OQ);
  }
  /// Sign bit flipped in the selected lanes: exactly x * -1, zeros included.
  static Vector flip_sign(Vector v, Mask which) {
    return _mm512_mask_xor_pd(v, which, v, _mm512_set1_pd(-0.0));
  }
  /// Columns x, y, z, w of eight frames to eight quaternions (x, y, z, w).
  static void store_quaternions(const Vector (&xyzw)[4], Eigen::Quaternion<double>* out, std::size_t stride) {
    const __m512i even = _mm512_setr_epi64(0, 1, 8, 9, 2, 3, 10, 11);
    const __m512i odd = _mm512_setr_epi64(4, 5, 12, 13, 6, 7, 14, 15);
    const __m512d xy_low = _mm512_unpacklo_pd(xyzw[0], xyzw[1]),
                  xy_high = _mm512_unpackhi_pd(xyzw[0], xyzw[1]);
    const __m512d zw_low = _mm512_unpacklo_pd(xyzw[2], xyzw[3]),
                  zw_high = _mm512_unpackhi_pd(xyzw[2], xyzw[3]);
    // Frames (0, 2), (4, 6), (1, 3), (5, 7).
    const __m512d pairs[4] = {
        _mm512_permutex2var_pd(xy_low, even, zw_low), _mm512_permutex2var_pd(xy_low, odd, zw_low),
        _mm512_permutex2var_pd(xy_high, even, zw_high), _mm512_permutex2var_pd(xy_high, odd, zw_high)};
    if (stride == 1) {  // contiguous: two quaternions per store
      double* const to = out->coeffs().data();
      _mm512_storeu_pd(to, _mm512_shuffle_f64x2(pairs[0], pairs[2], _MM_SHUFFLE(1, 0, 1, 0)));
      _mm512_storeu_pd(to + 8, _mm512_shuffle_f64x2(pairs[0], pairs[2], _MM_SHUFFLE(3, 2, 3, 2)));
      _mm512_storeu_pd(to + 16, _mm512_shuffle_f64x2(pairs[1], pairs[3], _MM_SHUFFLE(1, 0, 1, 0)));
      _mm512_storeu_pd(to + 24, _mm512_shuffle_f64x2(pairs[1], pairs[3], _MM_SHUFFLE(3, 2, 3, 2)));
      return;
    }
    constexpr int first_frame[4] = {0, 4, 1, 5};
    for (int p = 0; p < 4; ++p) {
      _mm256_storeu_pd(out[static_cast<std::size_t>(first_frame[p]) * stride].coeffs().data(),
                       _mm512_castpd512_pd256(pairs[p]));
      _mm256_storeu_pd(out[static_cast<std::size_t>(first_frame[p] + 2) * stride].coeffs().data(),
                       _mm512_extractf64x4_pd(pairs[p], 1));
    }
  }
};

template <>
struct Lanes<float> {
  static constexpr int frames = 16;
  using Vector = __m512;
  using Mask = __mmask16;
  static Vector load(const float* from) { return _mm512_loadu_ps(from); }
  static Vector broadcast(float x) { return _mm512_set1_ps(x); }
  static void store(float* to, Vector v) { _mm512_storeu_ps(to, v); }
  static Mask kind_bits(const std::uint8_t* kind, std::uint8_t bit) {
    const __m512i kinds = _mm512_cvtepu8_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(kind)));
    return _mm512_test_epi32_mask(kinds, _mm512_set1_epi32(bit));
  }
  static Vector blend(Mask take_second, Vector first, Vector second) {
    return _mm512_mask_blend_ps(take_second, first, second);
  }
  static Vector shift_in(Vector v, Vector previous) {
    return _mm512_permutex2var_ps(v, _mm512_setr_epi32(31, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14),
                                  previous);
  }
  static Vector multiply_add(Vector a, Vector b, Vector c) { return _mm512_fmadd_ps(a, b, c); }
  static Vector multiply(Vector a, Vector b) { return _mm512_mul_ps(a, b); }
  static Mask negative(Vector v) { return _mm512_cmp_ps_mask(v, _mm512_setzero_ps(), _CMP_LT_OQ); }
  static Mask near_zero(Vector v, float bound) {
    return _mm512_cmp_ps_mask(_mm512_abs_ps(v), _mm512_set1_ps(bound), _CMP_LT_OQ);
  }
  static Vector flip_sign(Vector v, Mask which) {
    return _mm512_mask_xor_ps(v, which, v, _mm512_set1_ps(-0.0f));
  }
  /// Columns x, y, z, w of sixteen frames to sixteen quaternions.
  static void store_quaternions(const Vector (&xyzw)[4], Eigen::Quaternion<float>* out, std::size_t stride) {
    const __m512 xy_low = _mm512_unpacklo_ps(xyzw[0], xyzw[1]),
                 xy_high = _mm512_unpackhi_ps(xyzw[0], xyzw[1]);
    const __m512 zw_low = _mm512_unpacklo_ps(xyzw[2], xyzw[3]),
                 zw_high = _mm512_unpackhi_ps(xyzw[2], xyzw[3]);
    // Vector p holds frames p, p + 4, p + 8, p + 12 (one per 128-bit lane).
    const __m512 frames_of[4] = {_mm512_shuffle_ps(xy_low, zw_low, _MM_SHUFFLE(1, 0, 1, 0)),
                                 _mm512_shuffle_ps(xy_low, zw_low, _MM_SHUFFLE(3, 2, 3, 2)),
                                 _mm512_shuffle_ps(xy_high, zw_high, _MM_SHUFFLE(1, 0, 1, 0)),
                                 _mm512_shuffle_ps(xy_high, zw_high, _MM_SHUFFLE(3, 2, 3, 2))};
    if (stride == 1) {  // contiguous: a 4x4 transpose of 128-bit lanes, four quaternions per store
      const __m512 low01 = _mm512_shuffle_f32x4(frames_of[0], frames_of[1], _MM_SHUFFLE(1, 0, 1, 0));
      const __m512 high01 = _mm512_shuffle_f32x4(frames_of[0], frames_of[1], _MM_SHUFFLE(3, 2, 3, 2));
      const __m512 low23 = _mm512_shuffle_f32x4(frames_of[2], frames_of[3], _MM_SHUFFLE(1, 0, 1, 0));
      const __m512 high23 = _mm512_shuffle_f32x4(frames_of[2], frames_of[3], _MM_SHUFFLE(3, 2, 3, 2));
      float* const to = out->coeffs().data();
      _mm512_storeu_ps(to, _mm512_shuffle_f32x4(low01, low23, _MM_SHUFFLE(2, 0, 2, 0)));
      _mm512_storeu_ps(to + 16, _mm512_shuffle_f32x4(low01, low23, _MM_SHUFFLE(3, 1, 3, 1)));
      _mm512_storeu_ps(to + 32, _mm512_shuffle_f32x4(high01, high23, _MM_SHUFFLE(2, 0, 2, 0)));
      _mm512_storeu_ps(to + 48, _mm512_shuffle_f32x4(high01, high23, _MM_SHUFFLE(3, 1, 3, 1)));
      return;
    }
    for (int p = 0; p < 4; ++p) {
      _mm_storeu_ps(out[static_cast<std::size_t>(p) * stride].coeffs().data(),
                    _mm512_castps512_ps128(frames_of[p]));
      _mm_storeu_ps(out[static_cast<std::size_t>(p + 4) * stride].coeffs().data(),
                    _mm512_extractf32x4_ps(frames_of[p], 1));
      _mm_storeu_ps(out[static_cast<std::size_t>(p + 8) * stride].coeffs().data(),
                    _mm512_extractf32x4_ps(frames_of[p], 2));
      _mm_storeu_ps(out[static_cast<std::size_t>(p + 12) * stride].coeffs().data(),
                    _mm512_extractf32x4_ps(frames_of[p], 3));
    }
  }
};

/// The output pass of resample_channel for Lanes<Scalar>::frames lanes of
/// block from `lane` on: exact frames take their input a, every frame goes on
/// the previous output frame's hemisphere (HemisphereChain's rule: flip the
/// running sign when the dot of consecutive raw frames is negative; last_raw
/// and sign are its state, updated), then out[i * stride] and
/// status[i * stride] = valid. False, and nothing written, when a lane is a
/// gap frame or a dot is too close to zero for its sign to be certain (the
/// scalar dot may round it differently): the caller then runs
/// HemisphereChain itself.
template <class Scalar, class Status>
EIGEN_ALWAYS_INLINE bool emit_group(const SlerpBlock<Scalar>& block, int lane, const std::uint8_t* kind,
                                    Eigen::Quaternion<Scalar>& last_raw, Scalar& sign,
                                    Eigen::Quaternion<Scalar>* out, Status* status, Status valid,
                                    std::size_t stride) {
  using L = Lanes<Scalar>;
  constexpr int frames = L::frames;
  if (L::kind_bits(kind, 2) != 0) return false;
  const typename L::Mask exact = L::kind_bits(kind, 1);
  const Scalar* const results[4] = {block.qx.data(), block.qy.data(), block.qz.data(), block.qw.data()};
  const Scalar* const inputs[4] = {block.ax.data(), block.ay.data(), block.az.data(), block.aw.data()};
  typename L::Vector raw[4], previous[4];
  for (int c = 0; c < 4; ++c) {
    raw[c] = L::blend(exact, L::load(results[c] + lane), L::load(inputs[c] + lane));
    previous[c] = L::shift_in(raw[c], L::broadcast(last_raw.coeffs()[c]));
  }
  typename L::Vector dot = L::multiply(raw[0], previous[0]);
  for (int c = 1; c < 4; ++c) dot = L::multiply_add(raw[c], previous[c], dot);
  // Rounding moves a dot of unit quaternions by a few epsilon at most.
  if (L::near_zero(dot, Scalar(1e-3)) != 0) return false;
  constexpr unsigned all = (1u << frames) - 1;
  unsigned flips = L::negative(dot);  // bit i: the sign changes at frame i
  for (int shift = 1; shift < frames; shift *= 2) flips ^= flips << shift;  // odd number of changes up to i
  const unsigned negated = (flips ^ (sign < Scalar(0) ? all : 0u)) & all;
  alignas(64) Scalar last[4][frames];
  for (int c = 0; c < 4; ++c) L::store(last[c], raw[c]);
  last_raw = Eigen::Quaternion<Scalar>(last[3][frames - 1], last[0][frames - 1], last[1][frames - 1],
                                       last[2][frames - 1]);
  sign = (negated >> (frames - 1)) & 1u ? Scalar(-1) : Scalar(1);
  for (int c = 0; c < 4; ++c) raw[c] = L::flip_sign(raw[c], static_cast<typename L::Mask>(negated));
  L::store_quaternions(raw, out, stride);
  for (std::size_t i = 0; i < frames; ++i) status[i * stride] = valid;
  return true;
}

}  // namespace presentpostures::detail::avx512

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

#endif
