// An outside project: loads a setup and checks the straight chain's tip.
#include <ballchain/field_model.hpp>
#include <ballchain/setup.hpp>

#include <cmath>
#include <iostream>

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const ballchain::Setup setup = ballchain::load_setup(argv[1]);
  const ballchain::FieldModel model(rig_model(setup));
  const Eigen::Vector3d tip = model.tip_m(Eigen::Vector2d::Zero());
  const Eigen::VectorXd q = model.field_T(Eigen::Vector2d::Zero());
  std::cout << "tip z " << tip.z() << " m, |q| " << q.norm() << " T\n";
  // Config I: the chain points down from 150 mm, L = 63.5 mm.
  return std::abs(tip.z() - (0.150 - setup.chain.length_m())) < 1e-12 && q.allFinite() ? 0 : 1;
}
