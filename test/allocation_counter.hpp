// SPDX-License-Identifier: BSD-3-Clause
// Counts heap allocations in a scope, in any build (the real-time contracts
// of ShapeEstimator::track()/estimate() and ShapeFilter::update()). Eigen's
// malloc guard (Eigen::internal::set_is_malloc_allowed) is an assertion that
// NDEBUG compiles out, and it sees only Eigen's own heap; this counter sees
// every allocation of the process: allocation_counter.cpp replaces every
// form of the global operator new / delete (plain, array, nothrow, aligned,
// sized) and malloc, calloc, realloc, memalign, aligned_alloc,
// posix_memalign, valloc, pvalloc (forwarding to glibc's __libc_* entry
// points). Under AddressSanitizer, which owns malloc and operator new, it
// installs the sanitizer's allocation hooks instead, which see both.
//
// Link allocation_counter.cpp into the test executable itself (the
// replacements must be in the program, not in a library that may not be
// pulled in); it also carries a self-test, AllocationCounter.SeesEveryForm,
// so each program that uses it proves the counter is live there.
#pragma once

namespace ballchain::testing {

/// Counts the allocations of every thread from construction to destruction
/// (or to count()). Not nestable; do not assert inside the scope (a failing
/// assertion allocates).
class AllocationCounter {
 public:
  AllocationCounter();
  ~AllocationCounter();
  AllocationCounter(const AllocationCounter&) = delete;
  AllocationCounter& operator=(const AllocationCounter&) = delete;
  /// Allocations since construction.
  [[nodiscard]] long count() const;
};

/// Allocations made by f().
template <typename F>
long allocations_in(F&& f) {
  AllocationCounter counter;
  f();
  return counter.count();
}

}  // namespace ballchain::testing
