// One Ipopt solve at a time per process. Ipopt's linear solver here is
// MUMPS in Debian's sequential build (libmumps-seq, with its MPI stub),
// which keeps global state: two Ipopt applications alive in two threads at
// once corrupt it (measured: the profile experiment with jerk cases on two
// threads aborted with "MPI_PACK_SIZE should not be called"). Every Ipopt
// application in revdmp is created, run and destroyed under this lock
// (declare the lock before the application, so that it is released after
// the application's destructor). Processes (sweeps, Slurm) are unaffected.
#pragma once

#include <mutex>

namespace revdmp {

/// Blocks until no other thread holds it; released when the returned lock
/// goes out of scope.
std::unique_lock<std::mutex> LockIpopt();

}  // namespace revdmp
