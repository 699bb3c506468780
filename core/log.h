// Minimal leveled logging to stderr. Thread-safe (one write per line).
#pragma once

#include <string_view>

namespace relight {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

// Messages below this level are dropped. Default kInfo; RELIGHT_LOG=debug|info|warning|error.
void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();
void Log(LogLevel level, std::string_view message);

inline void LogInfo(std::string_view m) { Log(LogLevel::kInfo, m); }
inline void LogWarning(std::string_view m) { Log(LogLevel::kWarning, m); }
inline void LogError(std::string_view m) { Log(LogLevel::kError, m); }

// Invariant check (programming errors only, never request data): logs and aborts.
[[noreturn]] void CheckFailed(const char* expr, const char* file, int line);
#define RELIGHT_CHECK(expr) \
  ((expr) ? static_cast<void>(0) : ::relight::CheckFailed(#expr, __FILE__, __LINE__))

}  // namespace relight
