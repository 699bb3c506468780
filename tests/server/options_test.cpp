// server/options: relightd's flags, their defaults and bounds, each error naming its flag.
#include "server/options.h"

#include <gtest/gtest.h>

namespace relight::server {
namespace {

TEST(OptionsTest, DefaultsAndBothSpellings) {
  StatusOr<ServerOptions> d = ParseServerFlags({});
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->listen, "127.0.0.1:50051");
  EXPECT_EQ(d->limits.max_upload_inflight_mb, 2048);
  EXPECT_EQ(d->limits.upload_idle_timeout_s, 60);
  EXPECT_EQ(d->limits.max_queued_edits, 256);
  EXPECT_EQ(d->refine_delay_ms, 300);
  StatusOr<ServerOptions> o =
      ParseServerFlags({"--max-upload-inflight-mb=0", "--upload-idle-timeout-s", "5", "--threads=3",
                        "--demo", "--max-queued-edits=0"});
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->limits.max_upload_inflight_mb, 0);
  EXPECT_EQ(o->limits.upload_idle_timeout_s, 5);
  EXPECT_EQ(o->threads, 3);
  EXPECT_TRUE(o->demo);
  EXPECT_EQ(o->limits.max_queued_edits, 0);
}

TEST(OptionsTest, EachBadFlagIsNamed) {
  const std::pair<std::vector<std::string>, const char*> cases[] = {
      {{"--threads=-1"}, "--threads"},
      {{"--max-image-pixels=lots"}, "--max-image-pixels"},
      {{"--max-upload-inflight-mb=1073741825"}, "--max-upload-inflight-mb: at most"},
      {{"--upload-idle-timeout-s=86401"}, "--upload-idle-timeout-s: at most"},
      {{"--upload-idle-timeout-s=-1"}, "--upload-idle-timeout-s"},
      {{"--max-queued-edits=-2"}, "--max-queued-edits"},
      {{"--refine-delay-ms=86400001"}, "--refine-delay-ms: at most"},
      {{"--refine-delay-ms=-1"}, "--refine-delay-ms"},
      {{"--max-queued-edits=4294967296"}, "--max-queued-edits: at most 2147483647"},
      {{"--refine-delay-ms=4294967296"}, "--refine-delay-ms: at most"},
      {{"--no-such-flag=1"}, "unknown flag --no-such-flag"},
      {{"--tls-cert=a.pem"}, "--tls-cert and --tls-key"},
      {{"--listen=localhost"}, "--listen"},
      {{"--auth-token="}, "--auth-token"},
      {{"--data-dir"}, "--data-dir: needs a value"},
  };
  for (const auto& [args, fragment] : cases) {
    StatusOr<ServerOptions> o = ParseServerFlags(args);
    ASSERT_FALSE(o.ok()) << fragment;
    EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(o.status().message().find(fragment), std::string::npos)
        << "\"" << o.status().message() << "\" lacks \"" << fragment << "\"";
  }
  // The upper bounds themselves are accepted.
  EXPECT_TRUE(
      ParseServerFlags({"--max-upload-inflight-mb=1073741824", "--upload-idle-timeout-s=86400"})
          .ok());
}

}  // namespace
}  // namespace relight::server
