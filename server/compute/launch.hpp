// Typed kernel launches. Every kernel's parameter list, as host types, is generated from
// the .cl sources at build time (compute/kernel_signatures.hpp, cmake/kernel_signatures.py:
// a buffer is a cl::Buffer, a scalar the cl_ type of its OpenCL type), and a Launch of a
// kernel takes exactly those types: a launch with an argument too many or too few, a
// buffer where a scalar goes, or a scalar of another type (a double for a float, a size_t
// for a uint) fails to compile, and so does one whose kernel has changed its parameters.
// Construction also checks the built kernel's argument count (a program from another
// source). A Launch holds its own cl::Kernel: one per thread, like the kernels it wraps.
//
//   Launch<sig::eval_bricks> k(rt.program());
//   k(cl::EnqueueArgs(queue, offset, global, local), prims, origins, ..., cl_uint(cull));
#pragma once
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>

#include "compute/cl.hpp"
#include "compute/kernel_signatures.hpp"

namespace cambium::compute {

namespace detail {
template <class Args>
struct FunctorOf;
template <class... Ts>
struct FunctorOf<std::tuple<Ts...>> {
    using type = cl::KernelFunctor<const Ts&...>;
};

template <class Args, class... Us>
struct SameArgs : std::false_type {};
template <class... Ts, class... Us>
struct SameArgs<std::tuple<Ts...>, Us...> {
    static constexpr bool value = [] {
        if constexpr (sizeof...(Ts) == sizeof...(Us)) return (std::is_same_v<Ts, Us> && ...);
        else return false;
    }();
};
}  // namespace detail

template <class Sig>
class Launch {
public:
    using Args = typename Sig::args;
    static constexpr size_t kArgs = std::tuple_size_v<Args>;

    explicit Launch(const cl::Program& program) : f_(cl::Kernel(program, Sig::name)) {
        const cl_uint n = f_.getKernel().template getInfo<CL_KERNEL_NUM_ARGS>();
        if (n != kArgs)
            throw std::logic_error(std::string("kernel ") + Sig::name + " takes " + std::to_string(n) +
                                   " arguments, its signature " + std::to_string(kArgs));
    }

    template <class... Us>
    cl::Event operator()(const cl::EnqueueArgs& where, const Us&... args) {
        static_assert(sizeof...(Us) == kArgs, "kernel launched with the wrong number of arguments");
        static_assert(detail::SameArgs<Args, Us...>::value,
                      "kernel argument of the wrong type (compute/kernel_signatures.hpp; convert scalars "
                      "explicitly: cl_uint(n), cl_float(h))");
        return f_(where, args...);
    }

private:
    typename detail::FunctorOf<Args>::type f_;
};

}  // namespace cambium::compute
