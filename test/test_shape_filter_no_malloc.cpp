// The real-time contract of ShapeFilter::update(): no heap allocation, in
// any build. Eigen's malloc guard is an assertion, compiled out by NDEBUG
// (Release, asan), so this binary counts allocations itself: it replaces
// malloc, calloc, realloc, aligned allocation and free (forwarding to
// glibc's __libc_* entry points; operator new and Eigen both end up in
// them); under AddressSanitizer, which owns malloc, it installs the
// sanitizer's allocation hooks instead. A self-test first proves the
// counter sees operator new, std::vector and Eigen's heap.

#include <gtest/gtest.h>

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

#include "ballchain/setup.hpp"
#include "ballchain/shape_filter.hpp"

namespace {
std::atomic<long> g_allocations{0};
std::atomic<bool> g_counting{false};
inline void note_allocation() {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

#if defined(__SANITIZE_ADDRESS__)
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, std::size_t),
                                                          void (*free_hook)(const volatile void*));
namespace {
void asan_malloc_hook(const volatile void*, std::size_t) { note_allocation(); }
void asan_free_hook(const volatile void*) {}
const int g_hooks_installed = __sanitizer_install_malloc_and_free_hooks(asan_malloc_hook, asan_free_hook);
}  // namespace
#else
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t size) {
  note_allocation();
  return __libc_malloc(size);
}
void* calloc(std::size_t n, std::size_t size) {
  note_allocation();
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t size) {
  note_allocation();
  return __libc_realloc(p, size);
}
void* memalign(std::size_t alignment, std::size_t size) {
  note_allocation();
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) {
  note_allocation();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
  note_allocation();
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return 12;  // ENOMEM
  *out = p;
  return 0;
}
void free(void* p) { __libc_free(p); }
}
#endif

namespace ballchain {
namespace {

struct Counting {
  Counting() {
    g_allocations = 0;
    g_counting = true;
  }
  ~Counting() { g_counting = false; }
  long count() const { return g_allocations.load(); }
};

TEST(NoMallocCounter, SeesNewVectorAndEigen) {
  long n_new = 0, n_vector = 0, n_eigen = 0;
  {
    Counting c;
    int* volatile p = new int(3);
    n_new = c.count();
    delete p;
  }
  {
    Counting c;
    std::vector<double> v(100, 1.0);
    n_vector = c.count();
    EXPECT_EQ(v[3], 1.0);
  }
  {
    Counting c;
    Eigen::VectorXd v = Eigen::VectorXd::Ones(100);
    n_eigen = c.count();
    EXPECT_EQ(v[3], 1.0);
  }
  EXPECT_GE(n_new, 1);
  EXPECT_GE(n_vector, 1);
  EXPECT_GE(n_eigen, 1);
}

template <int N>
void run_without_heap(const FilterOptions& options) {
  const Setup setup = load_setup(BALLCHAIN_CALIB_DIR "/paper_config_I.yaml");
  ShapeFilter<N> filter(rig_model(setup), options);
  const FieldModel& model = filter.model();
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 3e-6);
  // A sweep to the bend limit and beyond, an outlier, a NaN sensor, a
  // jump (re-initialisation by rejections), a time gap (re-initialisation),
  // a frame with too few channels.
  std::vector<typename ShapeFilter<N>::Channels> q;
  std::vector<double> t;
  for (int i = 0; i < 400; ++i) {
    typename ShapeFilter<N>::Channels s(12);
    double psi = std::min(3.3, 0.4 + 0.01 * i), phi = 0.3;
    if (i >= 300) {
      psi = 1.0;
      phi = 0.3 + kPi;
    }
    model.evaluate(gamma_from_phi_psi(phi, psi), s);
    for (int c = 0; c < 12; ++c) s[c] += noise(rng);
    if (i == 100) s.template segment<3>(6).array() += 500e-6;
    if (i >= 150 && i < 200) s.template segment<3>(3).setConstant(std::numeric_limits<double>::quiet_NaN());
    if (i == 250) s.setConstant(std::numeric_limits<double>::quiet_NaN());
    q.push_back(s);
    t.push_back(i * 2.033e-3 + (i >= 350 ? 1.0 : 0.0));
  }
  const FilterEstimate first = filter.update(q[0], t[0]);
  ASSERT_EQ(first.status, FilterStatus::kInitialised);
  int gated = 0, reinit = 0, predicted = 0, boundary = 0, nis_high = 0;
  long allocations = 0;
  {
    Counting c;
    for (std::size_t i = 1; i < q.size(); ++i) {
      const FilterEstimate e = filter.update(q[i], t[i], i == 120 ? 0x7 : 0);
      gated += e.gated;
      reinit += e.reinitialised;
      nis_high += e.reinit_cause == FilterReinitCause::kNisHigh;
      predicted += e.status == FilterStatus::kPredicted;
      boundary += e.shape.psi_rad > kPi - 1e-4;
    }
    filter.reset();
    const FilterEstimate again = filter.update(q[0], 10.0);
    reinit += again.reinitialised;
    allocations = c.count();
  }
  EXPECT_EQ(allocations, 0) << "update() allocated";
  if (options.gate_innovations) {
    EXPECT_GE(gated, 1);
  } else {
    EXPECT_GE(nis_high, 1);  // the running-NIS check's cold start ran too
  }
  EXPECT_GE(reinit, 3);  // the jump, the gap, reset()
  EXPECT_EQ(predicted, 1);
  EXPECT_GE(boundary, 10);
}

TEST(NoMalloc, FixedSizeImm) { run_without_heap<12>(FilterOptions()); }
TEST(NoMalloc, DynamicSizeImm) { run_without_heap<Eigen::Dynamic>(FilterOptions()); }
TEST(NoMalloc, FixedSizeImmGateOff) {
  FilterOptions o;
  o.gate_innovations = false;
  run_without_heap<12>(o);
}
TEST(NoMalloc, FixedSizeSingleModel) {
  FilterOptions o;
  o.adaptive = false;
  run_without_heap<12>(o);
}

}  // namespace
}  // namespace ballchain
