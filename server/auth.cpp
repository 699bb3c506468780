#include "server/auth.h"

#include <openssl/crypto.h>

namespace relight::server {

grpc::Status TokenAuthProcessor::Process(const InputMetadata& auth_metadata, grpc::AuthContext*,
                                         OutputMetadata* consumed_auth_metadata, OutputMetadata*) {
  auto it = auth_metadata.find("authorization");
  if (it == auth_metadata.end())
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "missing \"authorization: Bearer <token>\" metadata");
  const grpc::string_ref got = it->second;
  // Constant-time comparison: the token must not leak through timing.
  if (got.size() != expected_.size() ||
      CRYPTO_memcmp(got.data(), expected_.data(), expected_.size()) != 0)
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "wrong authorization token");
  consumed_auth_metadata->insert(std::make_pair(std::string(it->first.data(), it->first.size()),
                                                std::string(got.data(), got.size())));
  return grpc::Status::OK;
}

}  // namespace relight::server
