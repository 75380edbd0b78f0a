// SPDX-License-Identifier: BSD-3-Clause
// Arrays in: any array-like (a float64 NumPy array without a copy, else
// anything numpy.asarray takes: lists, tuples, other dtypes), checked for
// shape (and finiteness where NaN has no meaning) with a ValueError that
// names the argument. nanobind's own casters raise TypeError for a wrong
// shape and take no lists; the API promises ValueError with the reason.
#pragma once

#include <nanobind/nanobind.h>

#include <Eigen/Core>
#include <initializer_list>
#include <string>
#include <vector>

namespace ballchain::python {

namespace nb = nanobind;

/// An array argument: anything numpy.asarray takes (so typed in the stubs).
struct ArrayLike {
  ArrayLike() = default;
  ArrayLike(nb::handle h) : obj(h) {}  // NOLINT: implicit, any handle is array-like until read
  nb::handle obj;
  bool is_none() const { return obj.is_none(); }
};

/// Whether NaN / inf may appear: a field sample's NaN is a dropped channel
/// (the estimator's convention), a shape or a time must be finite.
enum class Finite { kRequired, kAllowNaN };

/// Reads a 1-D argument of out.size() entries into `out` (a fixed-size or
/// pre-sized vector: the hot path copies once and never allocates).
void read_vector(ArrayLike obj, const char* name, Finite finite, Eigen::Ref<Eigen::VectorXd> out);
inline Eigen::VectorXd vector_arg(ArrayLike obj, const char* name, Eigen::Index size, Finite finite) {
  Eigen::VectorXd out(size);
  read_vector(obj, name, finite, out);
  return out;
}

/// A 2-D argument of shape (rows, cols), -1 for any (rows >= 1), as a
/// row-major matrix (each row one sample).
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
RowMatrix matrix_arg(ArrayLike obj, const char* name, Eigen::Index rows, Eigen::Index cols, Finite finite);

/// Arrays out: a float64 NumPy array of `shape` that owns `values`
/// (row-major), for results with more than two axes.
nb::object numpy_array(std::vector<double>&& values, std::initializer_list<size_t> shape);

/// A ValueError: "name: problem".
[[noreturn]] void raise_value_error(const char* name, const std::string& problem);

}  // namespace ballchain::python

namespace nanobind::detail {
// ArrayLike passes any object through; reading it checks it (ValueError).
template <>
struct type_caster<ballchain::python::ArrayLike> {
  NB_TYPE_CASTER(ballchain::python::ArrayLike, const_name("numpy.typing.ArrayLike"))
  bool from_python(handle src, uint8_t, cleanup_list*) noexcept {
    value.obj = src;
    return true;
  }
};
}  // namespace nanobind::detail
