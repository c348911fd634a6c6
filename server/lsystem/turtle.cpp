// 3D turtle interpretation (see turtle.hpp for the frame and the symbol semantics).
#include "lsystem/turtle.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/problem.hpp"

namespace cambium::lsystem {
namespace {

using Vec = std::array<double, 3>;

Vec add(const Vec& a, const Vec& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec scale(const Vec& a, double k) { return {a[0] * k, a[1] * k, a[2] * k}; }
Vec lin(const Vec& a, double ka, const Vec& b, double kb) {
    return {a[0] * ka + b[0] * kb, a[1] * ka + b[1] * kb, a[2] * ka + b[2] * kb};
}
double dot(const Vec& a, const Vec& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec cross(const Vec& a, const Vec& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
Vec normalized(const Vec& a) { return scale(a, 1.0 / std::sqrt(dot(a, a))); }
bool finite(const Vec& a) { return std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]); }

constexpr double kPi = 3.14159265358979323846;

struct State {
    Vec pos{0, 0, 0};
    Vec h{0, 0, 1}, l{-1, 0, 0}, u{0, -1, 0};
    double width = 1.0;
    std::int64_t parent = -1;
};

[[noreturn]] void invalid(const std::string& detail, const std::string& pointer) {
    throw Problem(422, "invalid-lsystem", "Invalid L-system", detail, pointer);
}
[[noreturn]] void limit(const std::string& detail, const std::string& pointer) {
    throw Problem(422, "limit-exceeded", "Limit exceeded", detail, pointer);
}

std::string num(double v) {
    std::ostringstream o;
    o.precision(17);
    o << v;
    return o.str();
}

// Keeps H, L, U orthonormal and right-handed against rounding drift.
void orthonormalize(State& st) {
    st.h = normalized(st.h);
    st.l = normalized(lin(st.l, 1.0, st.h, -dot(st.l, st.h)));
    st.u = cross(st.h, st.l);
}

}  // namespace

bool turtle_symbol(char c) {
    switch (c) {
        case 'F': case 'f': case '+': case '-': case '&': case '^': case '\\': case '/': case '|': case '$':
        case '!': case '[': case ']':
            return true;
        default:
            return false;
    }
}

ModuleString turtle_modules(const ModuleString& s, std::vector<std::size_t>* positions) {
    ModuleString out;
    if (positions) positions->clear();
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!turtle_symbol(s[i].symbol)) continue;
        out.push_back(s[i]);
        if (positions) positions->push_back(i);
    }
    return out;
}

std::vector<TurtleInternode> interpret(const ModuleString& s, const TurtleParams& p, const TurtleLimits& lim,
                                       const std::string& pointer, const std::vector<std::size_t>* positions) {
    if (!std::isfinite(p.step) || !(p.step > 0)) invalid("turtle step must be finite and > 0, got " + num(p.step), pointer);
    if (!std::isfinite(p.angle)) invalid("turtle angle must be finite, got " + num(p.angle), pointer);
    if (!std::isfinite(p.width) || !(p.width > 0))
        invalid("turtle width must be finite and > 0, got " + num(p.width), pointer);

    Vec tropism{0, 0, 0};
    if (p.elasticity != 0) {
        if (!std::isfinite(p.elasticity)) invalid("turtle elasticity must be finite, got " + num(p.elasticity), pointer);
        const Vec t{p.tropism[0], p.tropism[1], p.tropism[2]};
        const double n = std::sqrt(dot(t, t));
        if (!finite(t) || !(n > 0)) invalid("turtle tropism vector must be finite and non-zero", pointer);
        tropism = scale(t, 1.0 / n);
    }

    std::vector<TurtleInternode> out;
    std::vector<State> stack;
    State st;
    st.width = p.width;

    for (std::size_t i = 0; i < s.size(); ++i) {
        const Module& m = s[i];
        const auto where = [&] { return " (module " + std::to_string(positions ? (*positions)[i] : i) + " '" + std::string(1, m.symbol) + "')"; };
        const auto angle_rad = [&] {
            const double a = m.params.empty() ? p.angle : m.params[0];
            if (!std::isfinite(a)) invalid("turn angle must be finite, got " + num(a) + where(), pointer);
            return a * kPi / 180.0;
        };
        const auto length = [&] {
            const double len = m.params.empty() ? p.step : m.params[0];
            if (!std::isfinite(len) || !(len > 0))
                invalid("step length must be finite and > 0, got " + num(len) + where(), pointer);
            return len;
        };
        // [H' L' U'] = [H L U] R_axis(a), see turtle.hpp.
        const auto rot_u = [&](double a) {  // H towards L
            const double c = std::cos(a), sn = std::sin(a);
            const Vec h = lin(st.h, c, st.l, sn), l = lin(st.h, -sn, st.l, c);
            st.h = h, st.l = l;
            orthonormalize(st);
        };
        const auto rot_l = [&](double a) {  // H away from U
            const double c = std::cos(a), sn = std::sin(a);
            const Vec h = lin(st.h, c, st.u, -sn), u = lin(st.h, sn, st.u, c);
            st.h = h, st.u = u;
            orthonormalize(st);
        };
        const auto rot_h = [&](double a) {  // L towards U
            const double c = std::cos(a), sn = std::sin(a);
            const Vec l = lin(st.l, c, st.u, sn), u = lin(st.l, -sn, st.u, c);
            st.l = l, st.u = u;
            orthonormalize(st);
        };

        switch (m.symbol) {
            case 'F': {
                const double len = length();
                const Vec end = add(st.pos, scale(st.h, len));
                if (!finite(end)) invalid("internode end is not finite" + where(), pointer);
                if (out.size() >= lim.max_internodes)
                    limit("more than " + std::to_string(lim.max_internodes) + " internodes" + where(), pointer);
                const double r = st.width / 2.0;
                const auto id = static_cast<std::int64_t>(out.size());
                out.push_back(TurtleInternode{id, st.parent, st.pos, end, r, r});
                st.pos = end;
                st.parent = id;
                if (p.elasticity != 0) {
                    // Rodrigues rotation of the frame about H x T by e |H x T|.
                    const Vec axis = cross(st.h, tropism);
                    const double sn = std::sqrt(dot(axis, axis));
                    if (sn > 1e-12) {
                        const Vec k = scale(axis, 1.0 / sn);
                        const double a = p.elasticity * sn, c = std::cos(a), s1 = std::sin(a);
                        const auto rot = [&](const Vec& v) {
                            return add(lin(v, c, cross(k, v), s1), scale(k, dot(k, v) * (1 - c)));
                        };
                        st.h = rot(st.h);
                        st.l = rot(st.l);
                        orthonormalize(st);
                    }
                }
                break;
            }
            case 'f': {
                const double len = length();
                if (!out.empty())
                    invalid("f (move) after a drawn internode would detach the skeleton" + where(), pointer);
                const Vec end = add(st.pos, scale(st.h, len));
                if (!finite(end)) invalid("turtle position is not finite" + where(), pointer);
                st.pos = end;
                break;
            }
            case '+': rot_u(angle_rad()); break;
            case '-': rot_u(-angle_rad()); break;
            case '&': rot_l(angle_rad()); break;
            case '^': rot_l(-angle_rad()); break;
            case '\\': rot_h(angle_rad()); break;
            case '/': rot_h(-angle_rad()); break;
            case '|': rot_u(kPi); break;
            case '$': {
                const Vec v{0, 0, 1};
                const Vec vh = cross(v, st.h);
                const double n = std::sqrt(dot(vh, vh));
                if (n >= 1e-9) {
                    st.l = scale(vh, 1.0 / n);
                    st.u = cross(st.h, st.l);
                }
                break;
            }
            case '!': {
                if (!m.params.empty()) {
                    const double w = m.params[0];
                    if (!std::isfinite(w) || !(w > 0))
                        invalid("width must be finite and > 0, got " + num(w) + where(), pointer);
                    st.width = w;
                }
                break;
            }
            case '[':
                if (stack.size() >= lim.max_depth)
                    limit("branch depth exceeds " + std::to_string(lim.max_depth) + where(), pointer);
                stack.push_back(st);
                break;
            case ']':
                if (stack.empty()) invalid("unbalanced ']' with no open '['" + where(), pointer);
                st = stack.back();
                stack.pop_back();
                break;
            default: break;
        }
    }
    if (!stack.empty()) invalid(std::to_string(stack.size()) + " unclosed '['", pointer);
    return out;
}

void pipe_model(std::vector<TurtleInternode>& nodes, double exponent, const std::string& pointer) {
    if (!std::isfinite(exponent) || exponent < 1 || exponent > 4)
        invalid("pipe model exponent must be in [1, 4], got " + num(exponent), pointer);
    const std::size_t n = nodes.size();
    std::vector<double> sum(n, 0.0), thickest(n, 0.0);
    std::vector<char> has_child(n, 0);
    for (std::size_t i = n; i-- > 0;) {
        TurtleInternode& t = nodes[i];
        if (has_child[i]) {
            t.base_radius = std::pow(sum[i], 1.0 / exponent);
            t.tip_radius = thickest[i];
        }
        if (t.parent >= 0) {
            const auto p = static_cast<std::size_t>(t.parent);
            has_child[p] = 1;
            sum[p] += std::pow(t.base_radius, exponent);
            thickest[p] = std::max(thickest[p], t.base_radius);
        }
    }
}

}  // namespace cambium::lsystem
