// magcal: programmer-error checks with a replaceable handler.
//
// Data-dependent outcomes (too few samples, degenerate motion, ...) are never asserted: they come
// back as a Status in a result. MAGCAL_ENSURE is for contract violations by the caller (a run-time
// size that does not match, a forgetting factor outside (0, 1]). The default handler prints the
// message to stderr and calls std::abort(); a user replaces it with set_ensure_handler(), for
// example to log and reset on an embedded target. The core never throws, so it builds with
// -fno-exceptions.
#pragma once

#include <cstdio>
#include <cstdlib>

namespace magcal {

/// Signature of the handler called when MAGCAL_ENSURE fails. It may not return (if it does, the
/// default behaviour, std::abort(), follows); with exceptions enabled it may throw.
using EnsureHandler = void (*)(const char* condition, const char* message, const char* file,
                               int line);

namespace detail {
inline EnsureHandler& ensure_handler_slot() noexcept {
  static EnsureHandler handler = nullptr;
  return handler;
}

// Not noexcept: a handler may throw (the Python bindings turn a failed check into an exception
// this way). Every MAGCAL_ENSURE sits in a function that is not noexcept either.
[[noreturn]] inline void ensure_failed(const char* condition, const char* message,
                                       const char* file, int line) {
  if (EnsureHandler h = ensure_handler_slot()) h(condition, message, file, line);
  std::fprintf(stderr, "magcal: %s:%d: check '%s' failed: %s\n", file, line, condition, message);
  std::abort();
}
}  // namespace detail

/// Installs a handler for failed MAGCAL_ENSURE checks and returns the previous one
/// (nullptr: the default, print and abort).
inline EnsureHandler set_ensure_handler(EnsureHandler handler) noexcept {
  EnsureHandler previous = detail::ensure_handler_slot();
  detail::ensure_handler_slot() = handler;
  return previous;
}

}  // namespace magcal

#define MAGCAL_ENSURE(condition, message)                                            \
  do {                                                                               \
    if (!(condition)) ::magcal::detail::ensure_failed(#condition, message, __FILE__, \
                                                      __LINE__);                     \
  } while (false)
