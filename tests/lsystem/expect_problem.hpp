// Shared by the L-system tests: expects a 422 Problem of this type whose detail contains
// `needle`, and (unless pointer is "*") whose pointer is `pointer`.
#pragma once
#include <gtest/gtest.h>

#include <functional>
#include <string>

#include "core/problem.hpp"

namespace cambium::lsystem::test {

inline void expect_problem(const std::function<void()>& f, const std::string& type, const std::string& needle,
                           const std::string& pointer = "*") {
    try {
        f();
        ADD_FAILURE() << "no Problem thrown (wanted " << type << ": " << needle << ")";
    } catch (const Problem& p) {
        EXPECT_EQ(p.status, 422);
        EXPECT_EQ(p.type, type) << p.detail;
        EXPECT_NE(p.detail.find(needle), std::string::npos) << "detail: " << p.detail;
        if (pointer != "*") { EXPECT_EQ(p.pointer, pointer) << p.detail; }
    }
}

}  // namespace cambium::lsystem::test
