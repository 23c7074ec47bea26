// Writes model JSON seeds for the 'model_json' fuzz target: models learned
// (with the project's own code) from a CSV demonstration, for both model kinds
// and every enumerated option, with few basis functions to keep them small.
//
//   gen_model_seeds DEMO.csv OUTDIR [RATE_HZ]   (rate: for a CSV without `t`)
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/primitive.hpp"

using namespace revdmp;

namespace {

bool Save(const std::string& path, const Primitive& p) {
  try {
    SaveModel(path, p);
    return true;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gen_model_seeds: %s: %s\n", path.c_str(), e.what());
    return false;
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3 && argc != 4) {
    std::fprintf(stderr, "usage: %s DEMO.csv OUTDIR [RATE_HZ]\n", argv[0]);
    return 2;
  }
  const std::string out = argv[2];
  int written = 0, failed = 0;
  try {
    DemoLoadOptions load;
    if (argc == 4) load.rate_hz = std::atof(argv[3]);
    const Demonstration demo = LoadCsv(argv[1], load);
    auto rdmp = [&](const std::string& name, RdmpOptions o) {
      try {
        const Primitive p = MakePrimitive(LearnRdmp(demo, o));
        (Save(out + "/" + name + ".json", p) ? written : failed)++;
      } catch (const std::exception& e) {
        std::fprintf(stderr, "gen_model_seeds: %s: %s\n", name.c_str(), e.what());
        ++failed;
      }
    };
    auto dmp = [&](const std::string& name, DmpOptions o) {
      try {
        const Primitive p = MakePrimitive(LearnDmp(demo, o));
        (Save(out + "/" + name + ".json", p) ? written : failed)++;
      } catch (const std::exception& e) {
        std::fprintf(stderr, "gen_model_seeds: %s: %s\n", name.c_str(), e.what());
        ++failed;
      }
    };
    RdmpOptions r;
    r.basis_count = 4;
    rdmp("rdmp_default", r);
    RdmpOptions r1 = r;
    r1.basis_count = 1;
    rdmp("rdmp_one_basis", r1);
    RdmpOptions r2 = r;
    r2.forcing_terms = ForcingTerms::kSingle;
    r2.stabilisation = Stabilisation::kRaw;
    r2.lde_form = LdeForm::kPrinted;
    r2.gating_support = GatingSupport::kAsymptotic;
    r2.speed_scales_forcing = false;
    r2.velocities = VelocitySource::kFiniteDifference;
    r2.regression.method = RegressionMethod::kLwr;
    r2.amplitude.mode = AmplitudeMode::kDisplacement;
    rdmp("rdmp_variants", r2);
    RdmpOptions r3 = r;
    r3.basis_count = 12;
    r3.gating_m = 1.5;
    r3.epsilon = 0.1;
    rdmp("rdmp_12", r3);

    DmpOptions d;
    d.basis_count = 4;
    dmp("dmp_default", d);
    DmpOptions d2 = d;
    d2.basis_count = 2;
    d2.regression.method = RegressionMethod::kLwr;
    d2.amplitude.mode = AmplitudeMode::kDisplacement;
    d2.velocities = VelocitySource::kFiniteDifference;
    dmp("dmp_variants", d2);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gen_model_seeds: %s\n", e.what());
    return 1;
  }
  std::printf("gen_model_seeds: %d model(s) written to %s\n", written, out.c_str());
  return failed == 0 && written > 0 ? 0 : 1;
}
