#pragma once

// A stand-in for nanoflann 1.5 and later, written for this project (it contains no nanoflann
// code): the part of that API that include/presentpostures/metrics.hpp uses, as nanoflann's
// CHANGELOG and headers describe it, with an exact brute-force search behind it. CI compiles
// and runs test_metrics against it (test_metrics_nanoflann_1_5_api, tests/CMakeLists.txt) so
// that the 1.5+ code path of metrics.hpp is built and tested, not only Debian 12's 1.4. What
// differs from 1.4 and is reproduced here:
// - SearchParams is gone; SearchParameters(float eps = 0, bool sorted = true) replaces it
//   (1.5.0: the ignored first argument "checks" was removed, the struct renamed).
// - KDTreeSingleIndexAdaptorParams(leaf_max_size, flags, n_thread_build) (1.5.0).
// - Result sets' addPoint returns bool (continue searching) (1.5.0).
// - NANOFLANN_VERSION above 0x150; 1.12 changed its encoding to 0xMMmmPP (0x010C01).
// The real headers (1.5.0, 1.6.0, 1.7.1, 1.9.0, 1.12.1) were checked by hand: docs/build.md.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#define NANOFLANN_VERSION 0x010C01

namespace nanoflann {

template <class DistanceType, class IndexType = std::size_t, class CountType = std::size_t>
class KNNResultSet {
 public:
  explicit KNNResultSet(CountType capacity) : capacity_(capacity) {}
  void init(IndexType* indices, DistanceType* distances) {
    indices_ = indices;
    distances_ = distances;
    count_ = 0;
  }
  CountType size() const { return count_; }
  bool empty() const { return count_ == 0; }
  bool full() const { return count_ == capacity_; }
  // Keeps the capacity_ smallest distances, in increasing order.
  bool addPoint(DistanceType distance, IndexType index) {
    CountType i = count_;
    for (; i > 0 && distances_[i - 1] > distance; --i) {
      if (i < capacity_) {
        distances_[i] = distances_[i - 1];
        indices_[i] = indices_[i - 1];
      }
    }
    if (i < capacity_) {
      distances_[i] = distance;
      indices_[i] = index;
    }
    if (count_ < capacity_) ++count_;
    return true;
  }
  DistanceType worstDist() const {
    return count_ < capacity_ ? std::numeric_limits<DistanceType>::max() : distances_[count_ - 1];
  }

 private:
  IndexType* indices_ = nullptr;
  DistanceType* distances_ = nullptr;
  CountType capacity_;
  CountType count_ = 0;
};

struct SearchParameters {
  SearchParameters(float eps_ = 0, bool sorted_ = true) : eps(eps_), sorted(sorted_) {}
  float eps;
  bool sorted;
};

enum class KDTreeSingleIndexAdaptorFlags { None = 0, SkipInitialBuildIndex = 1 };

struct KDTreeSingleIndexAdaptorParams {
  KDTreeSingleIndexAdaptorParams(std::size_t leaf_max_size_ = 10,
                                 KDTreeSingleIndexAdaptorFlags flags_ = KDTreeSingleIndexAdaptorFlags::None,
                                 unsigned int n_thread_build_ = 1)
      : leaf_max_size(leaf_max_size_), flags(flags_), n_thread_build(n_thread_build_) {}
  std::size_t leaf_max_size;
  KDTreeSingleIndexAdaptorFlags flags;
  unsigned int n_thread_build;
};

// Squared Euclidean distance, as nanoflann's.
template <class T, class DataSource, class DistanceType_ = T, class IndexType = std::uint32_t>
struct L2_Simple_Adaptor {
  using ElementType = T;
  using DistanceType = DistanceType_;
  const DataSource& data_source;
  explicit L2_Simple_Adaptor(const DataSource& source) : data_source(source) {}
  DistanceType evalMetric(const T* a, IndexType b_idx, std::size_t size) const {
    DistanceType result = DistanceType();
    for (std::size_t i = 0; i < size; ++i) {
      const DistanceType diff = a[i] - data_source.kdtree_get_pt(b_idx, static_cast<int>(i));
      result += diff * diff;
    }
    return result;
  }
};

// The index interface, searched by brute force (exact, like eps = 0 in nanoflann).
template <class Distance, class DatasetAdaptor, int DIM = -1, class IndexType = std::uint32_t>
class KDTreeSingleIndexAdaptor {
 public:
  using ElementType = typename Distance::ElementType;
  using DistanceType = typename Distance::DistanceType;

  KDTreeSingleIndexAdaptor(int dimensionality, const DatasetAdaptor& dataset,
                           const KDTreeSingleIndexAdaptorParams& params = {})
      : dim_(dimensionality), dataset_(dataset), distance_(dataset), params_(params) {
    struct BoundingBox {};
    BoundingBox box;
    (void)dataset_.kdtree_get_bbox(box);  // the adaptor must provide it, as nanoflann requires
  }
  KDTreeSingleIndexAdaptor(const KDTreeSingleIndexAdaptor&) = delete;
  KDTreeSingleIndexAdaptor& operator=(const KDTreeSingleIndexAdaptor&) = delete;

  template <class ResultSet>
  bool findNeighbors(ResultSet& result, const ElementType* vec, const SearchParameters& = {}) const {
    const std::size_t count = dataset_.kdtree_get_point_count();
    for (std::size_t i = 0; i < count; ++i) {
      const auto index = static_cast<IndexType>(i);
      if (!result.addPoint(distance_.evalMetric(vec, index, static_cast<std::size_t>(dim_)), index)) break;
    }
    return result.full();
  }

 private:
  int dim_;
  const DatasetAdaptor& dataset_;
  Distance distance_;
  KDTreeSingleIndexAdaptorParams params_;
};

}  // namespace nanoflann
