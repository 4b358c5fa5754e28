// A kernel's results handed to Python as numpy arrays that own their data: each Eigen object
// is moved to the heap and freed with its array. That costs about half what nanobind's Eigen
// caster does for a returned value (0.4-0.5 against 0.9-1.2 us an array; a tuple of eight
// vectors 8.6 us through the caster: bench/results/HISTORY.md, 2026-12-18 afternoon).
//     .def("step", numpy_results(&PlantCore::step))
#pragma once

#include <tuple>
#include <type_traits>
#include <utility>

#include <Eigen/Core>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

namespace ff {

// One result: an Eigen vector, matrix or array as a numpy array (1-D for a column vector),
// anything else as nanobind casts it.
template <class T>
nanobind::object to_python(T&& x) {
  using M = std::decay_t<T>;
  if constexpr (std::is_base_of_v<Eigen::DenseBase<M>, M>) {
    M* owned = new M(std::forward<T>(x));
    nanobind::capsule owner(owned, [](void* p) noexcept { delete static_cast<M*>(p); });
    const size_t shape[2] = {static_cast<size_t>(owned->rows()),
                             static_cast<size_t>(owned->cols())};
    const int64_t rows = owned->rows(), cols = owned->cols();
    const int64_t strides[2] = {M::IsRowMajor ? cols : 1, M::IsRowMajor ? 1 : rows};
    const bool vector = M::ColsAtCompileTime == 1;
    return nanobind::cast(nanobind::ndarray<nanobind::numpy, typename M::Scalar>(
        owned->data(), vector ? 1 : 2, shape, owner, vector ? nullptr : strides));
  } else {
    return nanobind::cast(std::forward<T>(x));
  }
}

// An Eigen result as to_python gives it, a std::tuple of results as a Python tuple of them.
template <class R>
nanobind::object results(R&& r) {
  using T = std::decay_t<R>;
  if constexpr (std::is_base_of_v<Eigen::DenseBase<T>, T>) {
    return to_python(std::forward<R>(r));
  } else {
    return std::apply([](auto&&... x) -> nanobind::object {
      return nanobind::make_tuple(to_python(std::move(x))...);
    }, std::forward<R>(r));
  }
}

// A member function bound so that its results come back through to_python.
template <class C, class R, class... A>
auto numpy_results(R (C::*f)(A...)) {
  return [f](C& self, A... a) { return results((self.*f)(std::forward<A>(a)...)); };
}

template <class C, class R, class... A>
auto numpy_results(R (C::*f)(A...) const) {
  return [f](const C& self, A... a) {
    return results((self.*f)(std::forward<A>(a)...));
  };
}

}  // namespace ff
