#include "revdmp/solvers/ipopt_lock.hpp"

namespace revdmp {

std::unique_lock<std::mutex> LockIpopt() {
  static std::mutex mutex;
  return std::unique_lock<std::mutex>(mutex);
}

}  // namespace revdmp
