// Errors are values: core/ reports invalid input with absl::Status / absl::StatusOr, and server/
// maps them to gRPC codes in one place (server/status_mapping.cpp). Messages name the offending
// field, file, channel or pixel so a user can fix the input without reading the code.
#pragma once

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"

namespace relight {

using absl::Status;
using absl::StatusOr;

// Evaluates an expression returning absl::Status and returns it from the caller on error.
#define RELIGHT_RETURN_IF_ERROR(expr)                  \
  do {                                                 \
    ::absl::Status _relight_status = (expr);           \
    if (!_relight_status.ok()) return _relight_status; \
  } while (0)

#define RELIGHT_CONCAT_INNER(a, b) a##b
#define RELIGHT_CONCAT(a, b) RELIGHT_CONCAT_INNER(a, b)
// Assigns the value of a StatusOr expression to `lhs`, or returns its status from the caller.
#define RELIGHT_ASSIGN_OR_RETURN(lhs, expr) \
  RELIGHT_ASSIGN_OR_RETURN_IMPL(RELIGHT_CONCAT(_relight_or_, __LINE__), lhs, expr)
#define RELIGHT_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                  \
  if (!tmp.ok()) return tmp.status();                 \
  lhs = std::move(tmp).value()

}  // namespace relight
