// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// OptionalJacobian<Rows, Cols>: an optional, size-checked Jacobian output
// parameter (as GTSAM's OptionalJacobian, manif's J_out_in). A function
// taking one is called with nothing (`{}` or nullptr: no Jacobian wanted),
// with a matrix (`J`) or with its address (`&J`). Inside, `if (J)` asks
// whether it is wanted and J.prepare(rows, cols) sizes it: a dynamic matrix
// is resized (no allocation when it already has the size), a fixed one must
// match (checked at compile time where the sizes are known, else at run time:
// std::invalid_argument naming both sizes). Row- and column-major targets both
// work; prepare() returns a strided map that writes straight into them.

#include <Eigen/Core>
#include <cstddef>
#include <stdexcept>
#include <string>

namespace ballchain {

namespace detail {
/// T in a non-deduced context (std::type_identity_t of C++20): a template
/// taking Vector2<T> deduces T from that, not from the Jacobian argument.
template <typename T>
struct NonDeduced {
  using type = T;
};
}  // namespace detail

template <int Rows, int Cols, typename Scalar = double>
class OptionalJacobian {
 public:
  using Map = Eigen::Map<Eigen::Matrix<Scalar, Rows, Cols>, Eigen::Unaligned, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>>;

  OptionalJacobian() = default;
  OptionalJacobian(std::nullptr_t) {}  // NOLINT(google-explicit-constructor): "no Jacobian"
  template <typename Derived>
  OptionalJacobian(Eigen::PlainObjectBase<Derived>& target) {  // NOLINT(google-explicit-constructor)
    bind(static_cast<Derived&>(target));
  }
  template <typename Derived>
  OptionalJacobian(Eigen::PlainObjectBase<Derived>* target) {  // NOLINT(google-explicit-constructor)
    if (target != nullptr) bind(static_cast<Derived&>(*target));
  }

  /// A Jacobian is wanted.
  explicit operator bool() const { return target_ != nullptr; }

  /// The output sized rows x cols (see above). Call only when wanted.
  Map prepare(Eigen::Index rows, Eigen::Index cols) const { return prepare_(target_, rows, cols); }

 private:
  template <typename Derived>
  void bind(Derived& target) {
    static_assert(Rows == Eigen::Dynamic || Derived::RowsAtCompileTime == Eigen::Dynamic ||
                      Derived::RowsAtCompileTime == Rows,
                  "OptionalJacobian: the matrix has the wrong number of rows");
    static_assert(Cols == Eigen::Dynamic || Derived::ColsAtCompileTime == Eigen::Dynamic ||
                      Derived::ColsAtCompileTime == Cols,
                  "OptionalJacobian: the matrix has the wrong number of columns");
    static_assert(std::is_same<typename Derived::Scalar, Scalar>::value, "OptionalJacobian: wrong scalar type");
    target_ = &target;
    prepare_ = [](void* p, Eigen::Index rows, Eigen::Index cols) -> Map {
      Derived& m = *static_cast<Derived*>(p);
      if (m.rows() != rows || m.cols() != cols) {
        const bool fits_fixed = (Derived::RowsAtCompileTime == Eigen::Dynamic || Derived::RowsAtCompileTime == rows) &&
                                (Derived::ColsAtCompileTime == Eigen::Dynamic || Derived::ColsAtCompileTime == cols) &&
                                (Derived::MaxRowsAtCompileTime == Eigen::Dynamic || rows <= Derived::MaxRowsAtCompileTime) &&
                                (Derived::MaxColsAtCompileTime == Eigen::Dynamic || cols <= Derived::MaxColsAtCompileTime);
        if (!fits_fixed) {
          throw std::invalid_argument("OptionalJacobian: a " + std::to_string(m.rows()) + " x " +
                                      std::to_string(m.cols()) + " matrix cannot hold a " + std::to_string(rows) +
                                      " x " + std::to_string(cols) + " Jacobian");
        }
        m.resize(rows, cols);
      }
      // Element (i, j) at data[i * inner + j * outer].
      const Eigen::Index outer = Derived::IsRowMajor ? 1 : m.outerStride();
      const Eigen::Index inner = Derived::IsRowMajor ? m.outerStride() : 1;
      return Map(m.data(), rows, cols, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(outer, inner));
    };
  }

  void* target_ = nullptr;
  Map (*prepare_)(void*, Eigen::Index, Eigen::Index) = nullptr;
};

}  // namespace ballchain
