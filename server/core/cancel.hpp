// Cooperative cancellation of a compute (docs/operations.md, "Cancellation").
//
// A compute is given a CancelCheck (may be empty); the layers poll it at their natural
// boundaries -- between pipeline stages and brick chunks (engine, compute), between flow
// steps (flow) -- and throw Cancelled when it returns true. Nothing partial escapes: the
// thrower's caller sees an exception, so nothing is cached. Polling is cheap (an atomic
// load behind a std::function), so checks can be frequent.
#pragma once
#include <functional>
#include <stdexcept>

namespace cambium {

using CancelCheck = std::function<bool()>;

struct Cancelled : std::runtime_error {
    Cancelled() : std::runtime_error("the compute was cancelled") {}
};

inline void throw_if_cancelled(const CancelCheck& c) {
    if (c && c()) throw Cancelled();
}

}  // namespace cambium
