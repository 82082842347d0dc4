// The one exception type of libtaptr: its message is meant for the user and
// names the file, tensor or option at fault.
#pragma once

#include <stdexcept>
#include <string>

namespace taptr {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A training step met a value it must not pass on (a NaN sampling
// location); the trainer skips the step instead of stopping.
class NonFiniteError : public Error {
 public:
  using Error::Error;
};

// An online tracker's interrupt flag was raised (a flush in a pipeline):
// the work in progress stopped between two stages.
class Interrupted : public Error {
 public:
  using Error::Error;
};

}  // namespace taptr
