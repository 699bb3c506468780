// The one mapping from core statuses to gRPC: codes one to one, messages verbatim, and internal
// failures without the server's directories.
#include "server/status_mapping.h"

#include <gtest/gtest.h>

namespace relight::server {
namespace {

TEST(StatusMappingTest, CodesMapOneToOneAndMessagesStay) {
  const grpc::Status s = ToGrpcStatus(absl::InvalidArgumentError("light.point.position: /x"));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(s.error_message(), "light.point.position: /x");  // not an internal failure: verbatim
  EXPECT_EQ(ToGrpcStatus(absl::NotFoundError("a")).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(ToGrpcStatus(absl::ResourceExhaustedError("a")).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
}

TEST(StatusMappingTest, InternalFailuresLoseTheServersDirectories) {
  const grpc::Status s = ToGrpcStatus(absl::InternalError(
      "create /var/lib/relight/scenes/s/references/r0.bytes.tmp: No space left on device"));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INTERNAL);
  EXPECT_EQ(s.error_message(), "create r0.bytes.tmp: No space left on device");
  EXPECT_EQ(WithoutServerPaths("rename \"/a/b/c.pb\" (and /d/e), /f/g: x"),
            "rename \"c.pb\" (and e), g: x");
  EXPECT_EQ(WithoutServerPaths("scenes/s/lights/l: 3/4 done"), "scenes/s/lights/l: 3/4 done");
  EXPECT_EQ(
      ToGrpcStatus(absl::DataLossError("/srv/x/lights.pb: not a valid Lights")).error_message(),
      "lights.pb: not a valid Lights");
}

}  // namespace
}  // namespace relight::server
