// The one place where core's absl::Status becomes a grpc::Status (core/status.h). Codes map one
// to one (absl and gRPC share the canonical code numbers); the message is kept verbatim, so the
// field / file / pixel it names reaches the client unchanged, except that INTERNAL, DATA_LOSS and
// UNKNOWN messages lose the server's directories (WithoutServerPaths; the log keeps them).
#pragma once

#include <grpcpp/support/status.h>

#include <string>
#include <string_view>

#include "core/status.h"

namespace relight::server {

grpc::Status ToGrpcStatus(const absl::Status& status);

// Every absolute path in `message` (a '/' at the start or after a space, quote or parenthesis, up
// to a space, ':', quote, ')' or ',') cut to its last component.
std::string WithoutServerPaths(std::string_view message);

}  // namespace relight::server
