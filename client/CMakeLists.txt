# relight: the command-line client. It talks only to the wire (relight_proto); core/ is used for
find_package(OpenSSL REQUIRED)
# camera JSON and image files.
file(GLOB _client_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(relight ${_client_sources})
target_include_directories(relight PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(relight PRIVATE relight_core relight_proto gRPC::grpc++ OpenSSL::Crypto relight_warnings)
# Reuses the server's precompiled header (third-party and generated headers only, no server code).
relight_precompile(relight REUSE relight_server)
