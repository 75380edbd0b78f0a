// SPDX-License-Identifier: BSD-3-Clause
// See allocation_counter.hpp.
#include "allocation_counter.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <memory>
#include <new>
#include <string>
#include <vector>

#if defined(__SANITIZE_ADDRESS__)
#define BALLCHAIN_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define BALLCHAIN_TEST_ASAN 1
#endif
#endif

namespace {
std::atomic<long> g_allocations{0};
std::atomic<bool> g_counting{false};
inline void note_allocation() noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

#if defined(BALLCHAIN_TEST_ASAN)
// The sanitizer's runtime defines malloc and operator new; its hooks see
// every allocation through either.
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
void* __libc_valloc(std::size_t);
void* __libc_pvalloc(std::size_t);
void __libc_free(void*);

// The C allocator: glibc lets a program replace these (its own calls to them
// from inside libc, e.g. strdup, go to glibc's directly and are not seen).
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
void* valloc(std::size_t size) {
  note_allocation();
  return __libc_valloc(size);
}
void* pvalloc(std::size_t size) {
  note_allocation();
  return __libc_pvalloc(size);
}
void free(void* p) { __libc_free(p); }
}

// operator new / delete, every replaceable form. Each counts once and takes
// its memory from glibc directly (not through the counting malloc above).
namespace {
void* counted_new(std::size_t size) {
  note_allocation();
  for (;;) {
    if (void* p = __libc_malloc(size == 0 ? 1 : size)) return p;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) throw std::bad_alloc();
    handler();
  }
}
void* counted_new(std::size_t size, std::align_val_t alignment) {
  note_allocation();
  const std::size_t a = std::max(static_cast<std::size_t>(alignment), sizeof(void*));
  for (;;) {
    if (void* p = __libc_memalign(a, size == 0 ? 1 : size)) return p;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) throw std::bad_alloc();
    handler();
  }
}
template <typename... A>
void* counted_new_nothrow(std::size_t size, A... alignment) noexcept {
  try {
    return counted_new(size, alignment...);
  } catch (...) {
    return nullptr;
  }
}
}  // namespace

void* operator new(std::size_t size) { return counted_new(size); }
void* operator new[](std::size_t size) { return counted_new(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return counted_new_nothrow(size); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return counted_new_nothrow(size); }
void* operator new(std::size_t size, std::align_val_t a) { return counted_new(size, a); }
void* operator new[](std::size_t size, std::align_val_t a) { return counted_new(size, a); }
void* operator new(std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_new_nothrow(size, a);
}
void* operator new[](std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_new_nothrow(size, a);
}
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { __libc_free(p); }
#endif

namespace ballchain::testing {

AllocationCounter::AllocationCounter() {
  g_allocations.store(0);
  g_counting.store(true);
}
AllocationCounter::~AllocationCounter() { g_counting.store(false); }
long AllocationCounter::count() const { return g_allocations.load(); }

namespace {

struct alignas(64) OverAligned {
  double x[8];
};

// Calls the allocator through a pointer the optimiser cannot see through,
// so no new/delete pair is elided.
template <typename T>
T launder_opaque(T value) {
  T volatile v = value;
  return v;
}

TEST(AllocationCounter, SeesEveryForm) {
  static volatile int sink = 0;
  const auto expect_counted = [](const char* what, long n) { EXPECT_GE(n, 1) << what << " not counted"; };
  expect_counted("new", allocations_in([] { delete launder_opaque(new int(3)); }));
  expect_counted("new[]", allocations_in([] { delete[] launder_opaque(new int[3]); }));
  expect_counted("nothrow new", allocations_in([] { delete launder_opaque(new (std::nothrow) int(3)); }));
  expect_counted("aligned new", allocations_in([] { delete launder_opaque(new OverAligned()); }));
  expect_counted("aligned new[]", allocations_in([] { delete[] launder_opaque(new OverAligned[2]); }));
  expect_counted("std::vector", allocations_in([] {
                   std::vector<int> v(launder_opaque(3));
                   sink = launder_opaque(v.data())[1];
                 }));
  expect_counted("std::string", allocations_in([] {
                   std::string s(launder_opaque(std::size_t{100}), 'x');
                   sink = launder_opaque(s.data())[99];
                 }));
  expect_counted("Eigen::VectorXd", allocations_in([] {
                   Eigen::VectorXd v = Eigen::VectorXd::Ones(launder_opaque(100));
                   sink = static_cast<int>(launder_opaque(v.data())[3]);
                 }));
  expect_counted("malloc", allocations_in([] { std::free(launder_opaque(std::malloc(launder_opaque(16)))); }));
  expect_counted("calloc", allocations_in([] { std::free(launder_opaque(std::calloc(2, launder_opaque(8)))); }));
  expect_counted("aligned_alloc", allocations_in([] { std::free(launder_opaque(std::aligned_alloc(64, 64))); }));
  // Nothing allocated: nothing counted.
  EXPECT_EQ(allocations_in([] { sink = launder_opaque(1) + 1; }), 0);
  EXPECT_EQ(sink, 2);
}

}  // namespace
}  // namespace ballchain::testing
