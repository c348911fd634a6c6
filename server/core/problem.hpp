// Typed request errors that become RFC 9457 problem+json responses.
//
// Contract: every layer that rejects caller data throws cambium::Problem (never exits,
// never throws a bare std::runtime_error for bad input). `pointer` is the RFC 6901 JSON
// pointer of the offending value in the request, or empty when the fault is not tied to
// one value. Programming errors and environment faults (no OpenCL device, out of disk)
// are std::runtime_error / std::logic_error and map to 5xx.
#pragma once
#include <stdexcept>
#include <string>

namespace cambium {

struct Problem : std::runtime_error {
    int status;           // HTTP status the fault maps to (400, 413, 422, ...)
    std::string type;     // short slug; the problem type URI is "https://cambium.dev/problems/<type>"
    std::string title;    // stable human summary of the type
    std::string detail;   // this occurrence, with the values involved
    std::string pointer;  // JSON pointer into the request body

    Problem(int status_, std::string type_, std::string title_, std::string detail_, std::string pointer_ = {})
        : std::runtime_error(detail_ + (pointer_.empty() ? std::string() : " (at " + pointer_ + ")")),
          status(status_), type(std::move(type_)), title(std::move(title_)),
          detail(std::move(detail_)), pointer(std::move(pointer_)) {}
};

}  // namespace cambium
