// Model files round-trip exactly and are validated field by field.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/workflow/synth.hpp"
#include "model_fixtures.hpp"
#include "revdmp/error.hpp"

namespace revdmp {
namespace {

void ExpectSameDynamics(const Primitive& a, const Primitive& b) {
  auto sa = a.MakeSystem(), sb = b.MakeSystem();
  ASSERT_EQ(sa->state_size(), sb->state_size());
  EXPECT_EQ(sa->dof_names(), sb->dof_names());
  const int n = sa->state_size();
  Eigen::VectorXd x(n), fa(n), fb(n);
  sa->InitialState(x);
  for (double lambda : {1.0, -1.0, 0.3}) {
    sa->SetSpeed(lambda);
    sb->SetSpeed(lambda);
    for (int k = 0; k < 5; ++k) {
      x.array() += 0.07 * (k + 1);
      sa->Derivatives(0.0, x, fa);
      sb->Derivatives(0.0, x, fb);
      EXPECT_EQ(fa, fb);  // %.17g round-trips doubles exactly
    }
  }
}

TEST(ModelJson, RoundTripsEveryRegisteredModelExactly) {
  for (const ModelDescriptor* d : RegisteredModels()) {
    const std::string kind = d->name;
    SCOPED_TRACE(kind);
    // The pose models need an orientation: the synthetic UR-style pose.
    const bool pose = kind == "pose" || kind == "quaternion-dmp";
    const Primitive p = Learn(kind, {pose ? SynthPoseCrossingPi(1) : testing::InsertionDemo()});
    const std::string text = ModelToJson(p);
    const Primitive q = ModelFromJson(text, "mem");
    EXPECT_EQ(q.kind(), kind);
    ExpectSameDynamics(p, q);
    EXPECT_EQ(ModelToJson(q), text);
  }
}

TEST(ModelJson, MalformedFilesNameTheField) {
  const Primitive p = MakePrimitive(LearnRdmp(testing::MonotoneDemo(), {}));
  const std::string good = ModelToJson(p);
  auto expect_error = [](const std::string& text, const std::string& needle) {
    try {
      ModelFromJson(text, "model.json");
      ADD_FAILURE() << "accepted a malformed model (expected '" << needle << "')";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_error("[1, 2]", "JSON object");
  expect_error("{\"format\": \"revdmp-model\", \"version\": 2}", "version 2");
  std::string s = good;
  s.replace(s.find("\"kind\": \"rdmp\""), 14, "\"kind\": \"gpr\"");
  expect_error(s, "'kind'");
  s = good;
  s.replace(s.find("\"gating_m\""), 10, "\"gatingm\"");
  expect_error(s, "options.gating_m");
  // Widths of the wrong length.
  nlohmann::json j = nlohmann::json::parse(good);
  j["basis"]["widths"].erase(0);
  expect_error(j.dump(), "basis.widths");
  j = nlohmann::json::parse(good);
  j["weights_fwd"][0][0] = "x";
  expect_error(j.dump(), "weights_fwd[0][0]");
  j = nlohmann::json::parse(good);
  j["options"]["epsilon"] = 2.0;
  expect_error(j.dump(), "epsilon");
}

}  // namespace
}  // namespace revdmp
