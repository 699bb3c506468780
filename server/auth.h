// Bearer-token authentication. gRPC runs an AuthMetadataProcessor only on secure transports, so
// relightd with --auth-token serves TLS (--tls-cert/--tls-key) or, without TLS, local credentials
// (LOCAL_TCP: loopback connections only). Clients send the token as plain call metadata
// "authorization: Bearer <token>" (not as call credentials, which gRPC drops on channels it
// considers insecure).
#pragma once

#include <grpcpp/security/auth_metadata_processor.h>

#include <string>

namespace relight::server {

class TokenAuthProcessor final : public grpc::AuthMetadataProcessor {
 public:
  explicit TokenAuthProcessor(std::string token) : expected_("Bearer " + std::move(token)) {}
  bool IsBlocking() const override { return false; }
  grpc::Status Process(const InputMetadata& auth_metadata, grpc::AuthContext* context,
                       OutputMetadata* consumed_auth_metadata,
                       OutputMetadata* response_metadata) override;

 private:
  std::string expected_;
};

}  // namespace relight::server
