// The plant's control tick in C++: the same equations, in the same order, as the Python
// reference (sim_bridge/plant.py, thrusters.py, contact.py); module sim_bridge._native.
//
// Equations of motion (Eq. 2 in Pinocchio's form, VSCMG joints included):
//     M(q) vdot + h(q, v) = S^T u + sum_j J_j^T F_j
// with the gimbals driven by a first-order rate servo and the wheels by the commanded
// acceleration (prescribed a_p); the free accelerations solve M_ff a_f = u_f - b_f with
// b = rnea(q, v, [0, a_p], fext). RK4 on the configuration manifold.
// A grasped target (grasp.py) is a free flyer of its own: with one, the state is the robot's
// (q, v) with the target's (q_g, v_g) stacked after it, and the grasp wrench loads the ee's joint.
#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <tuple>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/joint/joint-free-flyer.hpp>
#include <pinocchio/spatial/explog.hpp>

#include "model.hpp"
#include "results.hpp"
#include "sensors.hpp"
#include "thrusters.hpp"

namespace nb = nanobind;
using namespace ff;
using Eigen::VectorXd;
using Eigen::Ref;
using Force = pinocchio::Force;
using SE3 = pinocchio::SE3;
using Vector6 = Eigen::Matrix<double, 6, 1>;

namespace {

constexpr double TIME_EPS = 1e-9;    // plant.py TIME_EPS

// ------------------------------------------------------------------- contact
// contact.py ContactModel: bounding-sphere broad phase, narrow phase per feature.
enum ShapeType : int { CAPSULE = 0, SPHERE = 1, BOX = 2 };
enum ObstacleType : int { PLANE = 0, OBSTACLE_SPHERE = 1 };

struct Body {
  int joint, type;
  RowMatrixXd features;   // (k, 3) capsule ends / sphere centre / box corners, body frame
  double radius;
  Vec3 a, b;              // capsule p0, p1; box centre, half extents; sphere centre in a
  Vec3 bound_center;
  double bound_radius;

  Vec3 closest_core_point(const Vec3& x) const {
    if (type == CAPSULE) {
      const Vec3 d = b - a;
      const double u = std::clamp((x - a).dot(d) / std::max(d.dot(d), 1e-300), 0.0, 1.0);
      return a + u * d;
    }
    if (type == SPHERE) return a;
    return x.cwiseMax(a - b).cwiseMin(a + b);
  }
};

struct Obstacle {
  int type;
  Vec3 point, normal, center;
  double radius, stiffness, damping;
};

struct ScriptedForce {
  int joint;
  Vec3 point, force;
  double start, duration;
};

struct Applied { int joint; Vec3 point, force; };   // what /truth/contact sums

// -------------------------------------------------------------------- plant
class PlantCore {
 public:
  PlantCore(const Ref<const Eigen::VectorXi>& kinds, const Ref<const Eigen::VectorXi>& parents,
            const Ref<const RowMatrixXd>& placements, const Ref<const RowMatrixXd>& axes,
            const Ref<const RowMatrixXd>& inertias, const Ref<const Eigen::VectorXi>& gimbal_v,
            const Ref<const Eigen::VectorXi>& wheel_v, int n_free, double dt, int substeps,
            double servo_time_constant, double contact_margin)
      : model_(build_model(kinds, parents, placements, axes, inertias)), data_(model_),
        gimbal_v_(gimbal_v), wheel_v_(wheel_v), n_free_(n_free), dt_(dt), substeps_(substeps),
        servo_T_(servo_time_constant), margin_(contact_margin) {
    if (gimbal_v_.size() != wheel_v_.size())
      throw std::invalid_argument("PlantCore: gimbal and wheel index counts differ");
    fext_.assign(model_.njoints, Force::Zero());
    u_ = VectorXd::Zero(n_free_);
    rate_cmd_ = VectorXd::Zero(gimbal_v_.size());
    wheel_acc_ = VectorXd::Zero(wheel_v_.size());
  }

  void set_thrusters(double f_max, double pwm, double delay, double rise, double fall,
                     double min_on, const Ref<const RowMatrixXd>& force_map,
                     const Ref<const RowMatrixXd>& torque_map) {
    thrusters_.init(f_max, pwm, delay, rise, fall, min_on, force_map, torque_map);
    thrust_valid_ = false;
  }

  void add_body(int joint, int type, const Ref<const RowMatrixXd>& features, double radius,
                const Vec3& a, const Vec3& b, const Vec3& bound_center, double bound_radius) {
    bodies_.push_back({joint, type, features, radius, a, b, bound_center, bound_radius});
  }

  void add_obstacle(int type, const Vec3& point, const Vec3& normal, const Vec3& center,
                    double radius, double stiffness, double damping) {
    obstacles_.push_back({type, point, normal, center, radius, stiffness, damping});
  }

  void add_force(int joint, const Vec3& point, const Vec3& force, double start, double duration) {
    forces_.push_back({joint, point, force, start, duration});
  }

  // grasp.py Target: the target (mass, principal inertia about its CoM), the ee frame (its
  // joint, placement), the grasp's spring-damper and closing time (GraspGains) and the
  // scripted close and open times (open NaN: never).
  void set_target(double mass, const Vec3& inertia, int ee_joint, const Mat3& R_je,
                  const Vec3& p_je, double stiffness, double damping, double angular_stiffness,
                  double angular_damping, double closing_time, double close, double open) {
    if (ee_joint <= 0 || ee_joint >= model_.njoints)
      throw std::invalid_argument("PlantCore.set_target: no joint " + std::to_string(ee_joint));
    target_model_ = pinocchio::Model();
    target_model_.gravity.setZero();
    const auto j = target_model_.addJoint(0, pinocchio::JointModelFreeFlyer(), SE3::Identity(),
                                          "target");
    target_model_.appendBodyToJoint(
        j, pinocchio::Inertia(mass, Vec3::Zero(), Mat3(inertia.asDiagonal())), SE3::Identity());
    target_data_ = std::make_unique<pinocchio::Data>(target_model_);
    target_fext_.assign(target_model_.njoints, Force::Zero());
    ee_joint_ = ee_joint;
    jMe_ = SE3(R_je, p_je);
    k_ = stiffness; d_ = damping; k_r_ = angular_stiffness; d_r_ = angular_damping;
    closing_time_ = closing_time; close_ = close; open_ = open;
    closed_ = false;
  }

  // Target.release: the opening time brought forward to t.
  void release(double t) {
    if (std::isnan(open_) || t < open_) open_ = t;
  }

  // Target.update_grasp's outcome: closed with the handle gMh in the target's frame, or open.
  void set_grasp(bool closed, const Mat3& R_gh, const Vec3& p_gh) {
    if (!target_data_) throw std::logic_error("PlantCore.set_grasp: no target (set_target)");
    closed_ = closed;
    gMh_ = SE3(R_gh, p_gh);
  }

  void latch(double t_period, const Ref<const VectorXd>& on_times) {
    if (on_times.size() != thrusters_.n())
      throw std::invalid_argument("PlantCore.latch: wrong number of on-times");
    thrusters_.latch(t_period, on_times);
    thrust_valid_ = false;
  }

  // plant.py PlantSim.step after the commands are held: RK4 over the tick starting at t0.
  std::tuple<VectorXd, VectorXd> step(long tick, double t0, const Ref<const VectorXd>& q0,
                                      const Ref<const VectorXd>& v0,
                                      const Ref<const VectorXd>& rate_cmd,
                                      const Ref<const VectorXd>& wheel_acc,
                                      const Ref<const VectorXd>& u_free) {
    check_state(q0, v0);
    hold(rate_cmd, wheel_acc, u_free);
    const double h = dt_ / substeps_;
    VectorXd q = q0, v = v0;
    VectorXd q2(q0.size()), q3(q0.size()), q4(q0.size());
    for (int k = 0; k < substeps_; ++k) {
      const double t = t0 + k * h;
      begin_substep(t);
      const bool broad_phase = k == 0 && broad_phase_due(tick);
      if (broad_phase) {
        pinocchio::forwardKinematics(model_, data_, q.head(model_.nq), v.head(model_.nv));
        update_pairs(tick);
      }
      const VectorXd a1 = acceleration(t, q, v, broad_phase, nullptr);
      const VectorXd v2 = v + 0.5 * h * a1;
      integrate(q, (0.5 * h * v).eval(), q2);
      const VectorXd a2 = acceleration(t + 0.5 * h, q2, v2, false, nullptr);
      const VectorXd v3 = v + 0.5 * h * a2;
      integrate(q, (0.5 * h * v2).eval(), q3);
      const VectorXd a3 = acceleration(t + 0.5 * h, q3, v3, false, nullptr);
      const VectorXd v4 = v + h * a3;
      integrate(q, (h * v3).eval(), q4);
      const VectorXd a4 = acceleration(t + h, q4, v4, false, nullptr);
      const VectorXd dq = h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4);
      integrate(q, dq, q2);
      q = q2;
      v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
    }
    return {q, v};
  }

  // plant.py PlantSim.truth: (vdot, CoM in world, thrust of each thruster, the external
  // forces applied: joints, points in the joint frames, forces in world; the grasp wrench on
  // the ee in ee, force then torque, zero without a closed grasp).
  std::tuple<VectorXd, Vec3, VectorXd, Eigen::VectorXi, RowMatrixXd, RowMatrixXd, Vector6>
  truth(long tick, double t, const Ref<const VectorXd>& q_ref, const Ref<const VectorXd>& v_ref,
        const Ref<const VectorXd>& rate_cmd, const Ref<const VectorXd>& wheel_acc,
        const Ref<const VectorXd>& u_free) {
    check_state(q_ref, v_ref);
    hold(rate_cmd, wheel_acc, u_free);
    const VectorXd q = q_ref, v = v_ref;
    begin_substep(t);
    pinocchio::forwardKinematics(model_, data_, q.head(model_.nq), v.head(model_.nv));
    if (broad_phase_due(tick)) update_pairs(tick);
    std::vector<Applied> applied;
    const VectorXd a = acceleration(t, q, v, true, &applied);
    const Vec3 com = pinocchio::centerOfMass(model_, data_, q.head(model_.nq));
    const VectorXd f = thrusters_.forces(t);
    Eigen::VectorXi joints(applied.size());
    RowMatrixXd points(applied.size(), 3), forces(applied.size(), 3);
    for (std::size_t k = 0; k < applied.size(); ++k) {
      joints[k] = applied[k].joint;
      points.row(k) = applied[k].point.transpose();
      forces.row(k) = applied[k].force.transpose();
    }
    Vector6 wrist;
    wrist << wrist_R_.transpose() * wrist_f_, wrist_R_.transpose() * wrist_m_;
    return {a, com, f, joints, points, forces, wrist};
  }

 private:
  void check_state(const Ref<const VectorXd>& q, const Ref<const VectorXd>& v) const {
    const bool target = target_data_ != nullptr;
    if (q.size() != model_.nq + (target ? 7 : 0) || v.size() != model_.nv + (target ? 6 : 0))
      throw std::invalid_argument("PlantCore: q and v must have the model's nq and nv (with "
                                  "the target's 7 and 6 stacked after them when it has one)");
  }

  void hold(const Ref<const VectorXd>& rate_cmd, const Ref<const VectorXd>& wheel_acc,
            const Ref<const VectorXd>& u_free) {
    if (rate_cmd.size() != rate_cmd_.size() || wheel_acc.size() != wheel_acc_.size() ||
        u_free.size() != u_.size())
      throw std::invalid_argument("PlantCore: wrong command sizes");
    rate_cmd_ = rate_cmd; wheel_acc_ = wheel_acc; u_ = u_free;
  }

  void begin_substep(double t) {
    active_.clear();
    for (const auto& sf : forces_)
      if (sf.start - TIME_EPS <= t && t < sf.start + sf.duration - TIME_EPS) active_.push_back(&sf);
  }

  bool broad_phase_due(long tick) const { return !obstacles_.empty() && pairs_tick_ != tick; }

  // contact.py ContactModel.candidates, on the placements of data_ (body by body, then obstacle).
  void update_pairs(long tick) {
    pairs_.clear();
    for (std::size_t i = 0; i < bodies_.size(); ++i) {
      const Body& bd = bodies_[i];
      const auto& M = data_.oMi[bd.joint];
      const Vec3 c = M.rotation() * bd.bound_center + M.translation();
      for (std::size_t k = 0; k < obstacles_.size(); ++k) {
        const Obstacle& ob = obstacles_[k];
        const double gap = ob.type == PLANE ? (c - ob.point).dot(ob.normal) - bd.bound_radius
                                            : (c - ob.center).norm() - ob.radius - bd.bound_radius;
        if (gap < margin_) pairs_.emplace_back(i, k);
      }
    }
    pairs_tick_ = tick;
  }

  Vec3 thrust_force_, thrust_torque_;
  double thrust_t_ = 0.0;
  bool thrust_valid_ = false;

  // plant.py _thrust: the thrusters' wrench once per distinct time.
  void thrust(double t) {
    if (thrust_valid_ && thrust_t_ == t) return;
    if (thrusters_.idle()) {
      thrust_force_.setZero(); thrust_torque_.setZero();
    } else {
      const VectorXd f = thrusters_.forces(t);
      thrust_force_ = thrusters_.force_map * f;
      thrust_torque_ = thrusters_.torque_map * f;
    }
    thrust_t_ = t; thrust_valid_ = true;
  }

  void add_point_force(int joint, const Vec3& p_local, const Vec3& force_w, const Mat3& R) {
    const Vec3 f_local = R.transpose() * force_w;
    fext_[joint] += Force(f_local, p_local.cross(f_local));
  }

  // plant.py _external_wrenches: fext per joint (local frames), on forward kinematics done.
  void external_wrenches(double t, std::vector<Applied>* collect) {
    for (auto& f : fext_) f.setZero();
    thrust(t);
    fext_[1] = Force(thrust_force_, thrust_torque_);
    for (const auto& [i, k] : pairs_) {
      const Body& bd = bodies_[i];
      const Obstacle& ob = obstacles_[k];
      const Mat3& R = data_.oMi[bd.joint].rotation();
      const Vec3& p = data_.oMi[bd.joint].translation();
      auto apply = [&](const Vec3& point_w, const Vec3& n, double depth) {
        const Vec3 p_local = R.transpose() * (point_w - p);
        const auto& vel = data_.v[bd.joint];
        const Vec3 v_point_w = R * (vel.linear() + vel.angular().cross(p_local));
        const double depth_rate = -n.dot(v_point_w);
        const double magnitude = ob.stiffness * depth + ob.damping * depth_rate;
        const Vec3 force_w = std::max(magnitude, 0.0) * n;
        add_point_force(bd.joint, p_local, force_w, R);
        if (collect) collect->push_back({bd.joint, p_local, force_w});
      };
      if (ob.type == PLANE) {
        for (Eigen::Index f = 0; f < bd.features.rows(); ++f) {
          const Vec3 pt = R * bd.features.row(f).transpose() + p;
          const double dist = (pt - ob.point).dot(ob.normal) - bd.radius;
          if (dist < 0.0) apply(pt - bd.radius * ob.normal, ob.normal, -dist);
        }
      } else {
        const Vec3 core = R * bd.closest_core_point(R.transpose() * (ob.center - p)) + p;
        const Vec3 gap = core - ob.center;
        const double dist = gap.norm();
        const double depth = ob.radius + bd.radius - dist;
        if (depth > 0.0 && dist > 1e-12) {
          const Vec3 n = gap / dist;
          apply(core - bd.radius * n, n, depth);
        }
      }
    }
    for (const ScriptedForce* sf : active_) {
      add_point_force(sf->joint, sf->point, sf->force, data_.oMi[sf->joint].rotation());
      if (collect) collect->push_back({sf->joint, sf->point, sf->force});
    }
  }

  // plant.py PlantSim.integrate: pinocchio::integrate on the (stacked) state.
  void integrate(const VectorXd& x_q, const VectorXd& dx, VectorXd& out) const {
    if (!target_data_) {
      pinocchio::integrate(model_, x_q, dx, out);
      return;
    }
    // Plain vectors, the argument types libpinocchio_default instantiates (blocks would
    // instantiate integrate's joint visitors here again: minutes of compile).
    const auto nq = model_.nq, nv = model_.nv;
    const VectorXd q_r = x_q.head(nq), dq_r = dx.head(nv), q_g = x_q.tail(7), dq_g = dx.tail(6);
    VectorXd out_r(nq), out_g(7);
    pinocchio::integrate(model_, q_r, dq_r, out_r);
    pinocchio::integrate(target_model_, q_g, dq_g, out_g);
    out.head(nq) = out_r;
    out.tail(7) = out_g;
  }

  // grasp.py Target.engagement: up over the closing time from close, down from the opening.
  double engagement(double t) const {
    double e = std::min(std::max((t - close_) / closing_time_, 0.0), 1.0);
    if (!std::isnan(open_))
      e = std::min(e, 1.0 - std::min(std::max((t - open_) / closing_time_, 0.0), 1.0));
    return e;
  }

  // grasp.py Target.wrench_and_acceleration on the ee's kinematics in data_: the grasp wrench
  // (when closed) added to the ee joint's fext, and the target's acceleration under its
  // opposite, applied at the ee origin.
  VectorXd target_acceleration(double t, const VectorXd& q_g, const VectorXd& v_g) {
    Force f_target = Force::Zero();
    wrist_f_.setZero();
    wrist_m_.setZero();
    if (closed_) {
      const Eigen::Quaterniond quat(q_g[6], q_g[3], q_g[4], q_g[5]);
      const SE3 oMg(quat.toRotationMatrix(), q_g.head<3>());
      const Mat3& R_g = oMg.rotation();
      const SE3 oMh = oMg * gMh_;
      const Vec3 w_g = R_g * v_g.tail<3>();
      const Vec3 v_h = R_g * v_g.head<3>() + w_g.cross(oMh.translation() - oMg.translation());
      const auto& oMj = data_.oMi[ee_joint_];
      const auto& vel = data_.v[ee_joint_];
      const Mat3& R = oMj.rotation();
      const SE3 oMe = oMj * jMe_;
      const Vec3 v_e = R * (vel.linear() + vel.angular().cross(jMe_.translation()));
      const Vec3 w_e = R * vel.angular();
      const Mat3 R_eh = oMe.rotation().transpose() * oMh.rotation();
      // grasp.py grasp_wrench: f = e (k (p_h - p_e) + d (v_h - v_e)),
      // m = e (k_r R_e log3(R_e^T R_h) + d_r (omega_g - omega_e))
      const double e = engagement(t);
      wrist_f_ = e * (k_ * (oMh.translation() - oMe.translation()) + d_ * (v_h - v_e));
      wrist_m_ = e * (k_r_ * (oMe.rotation() * pinocchio::log3(R_eh)) + d_r_ * (w_g - w_e));
      wrist_R_ = oMe.rotation();
      const Vec3 f_local = R.transpose() * wrist_f_;
      fext_[ee_joint_] += Force(f_local, R.transpose() * wrist_m_ +
                                             jMe_.translation().cross(f_local));
      const Vec3 f_g = R_g.transpose() * -wrist_f_;
      const Vec3 lever = R_g.transpose() * (oMe.translation() - oMg.translation());
      f_target = Force(f_g, R_g.transpose() * -wrist_m_ + lever.cross(f_g));
    }
    target_fext_[1] = f_target;
    // q, v, tau as the Refs libpinocchio_default instantiates aba for (a Vector6 tau or
    // VectorXd arguments would instantiate its joint visitors here again: minutes of compile)
    using CRef = Ref<const VectorXd>;
    return pinocchio::aba(target_model_, *target_data_, CRef(q_g), CRef(v_g),
                          CRef(VectorXd::Zero(6)), target_fext_);
  }

  // plant.py PlantSim.acceleration (with a target: on the stacked state).
  VectorXd acceleration(double t, const VectorXd& x_q, const VectorXd& x_v, bool kinematics_done,
                        std::vector<Applied>* collect) {
    const bool target = target_data_ != nullptr;
    const VectorXd q = x_q.head(model_.nq), v = x_v.head(model_.nv);
    if (!kinematics_done && (!pairs_.empty() || !active_.empty() || (target && closed_)))
      pinocchio::forwardKinematics(model_, data_, q, v);
    external_wrenches(t, collect);
    VectorXd a_g;
    if (target) a_g = target_acceleration(t, x_q.tail(7), x_v.tail(6));
    VectorXd a = VectorXd::Zero(model_.nv);
    for (Eigen::Index k = 0; k < gimbal_v_.size(); ++k)
      a[gimbal_v_[k]] = (rate_cmd_[k] - v[gimbal_v_[k]]) / servo_T_;
    for (Eigen::Index k = 0; k < wheel_v_.size(); ++k) a[wheel_v_[k]] = wheel_acc_[k];
    const VectorXd b = pinocchio::rnea(model_, data_, q, v, a, fext_);
    // as pin.crba; q as the Ref libpinocchio_default instantiates crba for
    pinocchio::crba(model_, data_, Ref<const VectorXd>(q), pinocchio::Convention::LOCAL);
    llt_.compute(data_.M.topLeftCorner(n_free_, n_free_).selfadjointView<Eigen::Upper>());
    if (llt_.info() != Eigen::Success)
      throw std::runtime_error("mass matrix not positive definite");
    a.head(n_free_) = llt_.solve(u_ - b.head(n_free_));
    if (!target) return a;
    VectorXd stacked(a.size() + 6);
    stacked << a, a_g;
    return stacked;
  }

  pinocchio::Model model_;
  pinocchio::Data data_;
  Eigen::VectorXi gimbal_v_, wheel_v_;
  int n_free_;
  double dt_;
  int substeps_;
  double servo_T_, margin_;
  Thrusters thrusters_;
  std::vector<Body> bodies_;
  std::vector<Obstacle> obstacles_;
  std::vector<ScriptedForce> forces_;
  std::vector<const ScriptedForce*> active_;
  std::vector<std::pair<std::size_t, std::size_t>> pairs_;
  long pairs_tick_ = -1;
  pinocchio::container::aligned_vector<Force> fext_;
  VectorXd u_, rate_cmd_, wheel_acc_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
  // The target (set_target): its model and data, the ee frame, the grasp's state and gains,
  // the last evaluation's grasp wrench on the ee (world, about the ee origin) and R_e.
  pinocchio::Model target_model_;
  std::unique_ptr<pinocchio::Data> target_data_;
  pinocchio::container::aligned_vector<Force> target_fext_;
  int ee_joint_ = 0;
  SE3 jMe_ = SE3::Identity(), gMh_ = SE3::Identity();
  double k_ = 0.0, d_ = 0.0, k_r_ = 0.0, d_r_ = 0.0;
  double closing_time_ = 1.0, close_ = 0.0, open_ = 0.0;
  bool closed_ = false;
  Vec3 wrist_f_ = Vec3::Zero(), wrist_m_ = Vec3::Zero();
  Mat3 wrist_R_ = Mat3::Identity();
};

}  // namespace

NB_MODULE(_native, m) {
  m.doc() = "The plant's control tick and the sensor models, compiled (sim_bridge/plant.py "
            "and sensors.py are the reference).";
  // The nodes freeze their objects out of the garbage collector (nodes.runtime.spin_all), so
  // instances are still alive when the interpreter unloads the module: not a leak to report.
  nanobind::set_leak_warnings(false);
  nb::class_<PlantCore>(m, "PlantCore")
      .def(nb::init<const Ref<const Eigen::VectorXi>&, const Ref<const Eigen::VectorXi>&,
                    const Ref<const RowMatrixXd>&, const Ref<const RowMatrixXd>&,
                    const Ref<const RowMatrixXd>&, const Ref<const Eigen::VectorXi>&,
                    const Ref<const Eigen::VectorXi>&, int, double, int, double, double>(),
           nb::arg("kinds"), nb::arg("parents"), nb::arg("placements"), nb::arg("axes"),
           nb::arg("inertias"), nb::arg("gimbal_v"), nb::arg("wheel_v"), nb::arg("n_free"),
           nb::arg("dt"), nb::arg("substeps"), nb::arg("servo_time_constant"),
           nb::arg("contact_margin"))
      .def("set_thrusters", &PlantCore::set_thrusters)
      .def("add_body", &PlantCore::add_body)
      .def("add_obstacle", &PlantCore::add_obstacle)
      .def("add_force", &PlantCore::add_force)
      .def("set_target", &PlantCore::set_target)
      .def("set_grasp", &PlantCore::set_grasp)
      .def("release", &PlantCore::release)
      .def("latch", &PlantCore::latch)
      .def("step", numpy_results(&PlantCore::step))
      .def("truth", numpy_results(&PlantCore::truth));
  bind_sensors(m);
}
