// Error type for bad input (files, options, data). Carries one message that names
// the file (or source), the field and what is wrong. Thrown by loaders in core;
// app catches it, prints the message once and exits non-zero.
#pragma once

#include <stdexcept>
#include <string>

namespace digiteyes {

class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace digiteyes
