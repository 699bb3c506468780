// The precompiled header of relight_server, reused by relightd, the `relight` client, the
// integration tests and service_bench: core's third-party headers plus gRPC and the generated
// messages and stubs (relight.pb.h alone is 600 KB; server/relightd_main.cpp: 19.7 s without,
// 15.5 s with it on the 2-vCPU CI machine). See core/precompiled.h.
#pragma once

#include <grpcpp/grpcpp.h>

#include "core/precompiled.h"
#include "relight/v1/relight.grpc.pb.h"
#include "relight/v1/relight.pb.h"
