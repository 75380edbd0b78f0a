// SPDX-License-Identifier: BSD-3-Clause
#include "arrays.hpp"

#include <nanobind/ndarray.h>

#include <cmath>
#include <string>

namespace ballchain::python {

using namespace nb::literals;

namespace {

using Float64Array = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;

std::string shape_string(const Float64Array& a) {
  std::string s = "(";
  for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// The argument as a C-contiguous float64 array: itself when it is one
// (no copy), else numpy.asarray(obj, dtype=float64, order="C").
Float64Array as_float64(nb::handle obj, const char* name, nb::object& keep_alive) {
  Float64Array array;
  if (nb::try_cast(obj, array, /*convert=*/false)) return array;
  try {
    nb::module_ numpy = nb::module_::import_("numpy");
    keep_alive = numpy.attr("ascontiguousarray")(obj, "dtype"_a = "float64");
  } catch (nb::python_error& e) {
    raise_value_error(name, std::string("not an array of numbers (") + e.what() + ")");
  }
  if (!nb::try_cast(keep_alive, array, false)) raise_value_error(name, "not an array of numbers");
  return array;
}

void check_finite(const double* data, size_t n, const char* name, Finite finite) {
  if (finite != Finite::kRequired) return;
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(data[i])) raise_value_error(name, "entry " + std::to_string(i) + " is not finite");
  }
}

}  // namespace

void raise_value_error(const char* name, const std::string& problem) {
  throw nb::value_error((std::string(name) + ": " + problem).c_str());
}

void read_vector(ArrayLike array_like, const char* name, Finite finite, Eigen::Ref<Eigen::VectorXd> out) {
  const Eigen::Index size = out.size();
  nb::object keep_alive;
  const Float64Array a = as_float64(array_like.obj, name, keep_alive);
  if (a.ndim() != 1 || static_cast<Eigen::Index>(a.shape(0)) != size) {
    raise_value_error(name, "expected shape (" + std::to_string(size) + ",), got " + shape_string(a));
  }
  check_finite(a.data(), a.size(), name, finite);
  out = Eigen::Map<const Eigen::VectorXd>(a.data(), size);
}

nb::object numpy_array(std::vector<double>&& values, std::initializer_list<size_t> shape) {
  auto* owned = new std::vector<double>(std::move(values));
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
  return nb::cast(nb::ndarray<nb::numpy, double>(owned->data(), shape.size(), shape.begin(), owner));
}

RowMatrix matrix_arg(ArrayLike array_like, const char* name, Eigen::Index rows, Eigen::Index cols, Finite finite) {
  nb::object keep_alive;
  const Float64Array a = as_float64(array_like.obj, name, keep_alive);
  const auto dim = [](Eigen::Index d, const char* any) { return d < 0 ? std::string(any) : std::to_string(d); };
  const std::string want = "(" + dim(rows, "n") + ", " + dim(cols, "m") + ")";
  if (a.ndim() != 2 || (cols >= 0 && static_cast<Eigen::Index>(a.shape(1)) != cols) ||
      (rows >= 0 && static_cast<Eigen::Index>(a.shape(0)) != rows)) {
    raise_value_error(name, "expected shape " + want + ", got " + shape_string(a));
  }
  if (a.shape(0) == 0) raise_value_error(name, "no rows");
  check_finite(a.data(), a.size(), name, finite);
  return Eigen::Map<const RowMatrix>(a.data(), a.shape(0), a.shape(1));
}

}  // namespace ballchain::python
