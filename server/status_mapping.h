// The one place where core's absl::Status becomes a grpc::Status (core/status.h). Codes map one
// to one (absl and gRPC share the canonical code numbers); the message is kept verbatim, so the
// field / file / pixel it names reaches the client unchanged.
#pragma once

#include <grpcpp/support/status.h>

#include "core/status.h"

namespace relight::server {

grpc::Status ToGrpcStatus(const absl::Status& status);

}  // namespace relight::server
