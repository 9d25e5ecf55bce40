// pybind11 glue for gpsafe._core: conversions and argument names only, no logic.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "gpsafe/compiled_function.hpp"
#include "gpsafe/cvode_plant.hpp"
#include "gpsafe/episode.hpp"
#include "gpsafe/gp.hpp"
#include "gpsafe/interrupt.hpp"
#include "gpsafe/kernels.hpp"
#include "gpsafe/use_guard.hpp"

namespace py = pybind11;
using gpsafe::CompiledFunction;
using gpsafe::CvodePlant;
using gpsafe::RowMatrixXd;
using gpsafe::SEKernel;
using gpsafe::StructuredGP;

namespace {

unsigned long g_main_thread = 0;

// Polled by long loops in the core: raises KeyboardInterrupt (or whatever a signal handler
// raised) in the main thread, which is where Python handles signals.
void python_interrupt_hook() {
  if (PyThread_get_thread_ident() != g_main_thread) return;
  py::gil_scoped_acquire gil;
  if (PyErr_CheckSignals() != 0) throw py::error_already_set();
}

gpsafe::BudgetPolicy budget_policy_of(const std::string& name) {
  if (name == "oldest") return gpsafe::BudgetPolicy::Oldest;
  if (name == "nearest") return gpsafe::BudgetPolicy::Nearest;
  throw std::invalid_argument("budget policy must be 'oldest' or 'nearest', got '" + name + "'");
}

std::string budget_policy_name(gpsafe::BudgetPolicy p) {
  return p == gpsafe::BudgetPolicy::Oldest ? "oldest" : "nearest";
}

py::tuple gp_state(const StructuredGP& gp) {
  const auto& j = gp.jitter_policy();
  return py::make_tuple(gp.parts(), gp.noise_std(), gp.weighted(),
                        py::make_tuple(j.first, j.factor, j.max, j.min_pivot_rel), gp.X(), gp.W(), gp.y(), gp.budget(),
                        budget_policy_name(gp.budget_policy()));
}

StructuredGP gp_from_state(const py::tuple& t) {
  if (t.size() != 7 && t.size() != 9) throw std::runtime_error("StructuredGP: bad pickle state");
  const auto jt = t[3].cast<py::tuple>();
  gpsafe::JitterPolicy jp{jt[0].cast<double>(), jt[1].cast<double>(), jt[2].cast<double>(), jt[3].cast<double>()};
  StructuredGP gp(t[0].cast<std::vector<SEKernel>>(), t[1].cast<double>(), t[2].cast<bool>(), jp);
  gp.fit(t[4].cast<RowMatrixXd>(), t[5].cast<RowMatrixXd>(), t[6].cast<Eigen::VectorXd>());
  if (t.size() == 9) gp.set_budget(t[7].cast<int>(), budget_policy_of(t[8].cast<std::string>()));
  return gp;
}

// Calls a compiled function on dense numpy inputs; returns dense outputs (column-major order).
std::vector<Eigen::VectorXd> call_function(const CompiledFunction& f, const std::vector<Eigen::VectorXd>& args) {
  if (static_cast<int>(args.size()) != f.n_in())
    throw std::invalid_argument(f.name() + ": expected " + std::to_string(f.n_in()) + " inputs");
  std::vector<const double*> arg;
  for (int i = 0; i < f.n_in(); ++i) {
    if (args[i].size() != f.numel_in(i))
      throw std::invalid_argument(f.name() + ": input " + std::to_string(i) + " must have " +
                                  std::to_string(f.numel_in(i)) + " entries");
    arg.push_back(args[i].data());
  }
  std::vector<Eigen::VectorXd> out;
  std::vector<double*> res;
  for (int i = 0; i < f.n_out(); ++i) out.emplace_back(f.numel_out(i));
  for (auto& o : out) res.push_back(o.data());
  f.call(arg.data(), res.data());
  return out;
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "gpsafe C++ core: GP regression with incrementally maintained Cholesky factors";

  py::register_exception<gpsafe::NotPositiveDefinite>(m, "NotPositiveDefiniteError", PyExc_ValueError);
  py::register_exception<gpsafe::ConcurrentUse>(m, "ConcurrentUseError", PyExc_RuntimeError);
  g_main_thread = py::module_::import("threading").attr("main_thread")().attr("ident").cast<unsigned long>();
  gpsafe::set_interrupt_hook(&python_interrupt_hook);

  py::class_<SEKernel>(m, "SEKernel", "Squared-exponential ARD kernel. Immutable: safe to share between threads.")
      .def(py::init<const Eigen::VectorXd&, double>(), py::arg("length_scales"), py::arg("signal_std"))
      .def_property_readonly("length_scales", &SEKernel::length_scales)
      .def_property_readonly("signal_std", &SEKernel::signal_std)
      .def_property_readonly("dim", &SEKernel::dim)
      .def("log_params", &SEKernel::log_params)
      .def("__call__", &SEKernel::operator(), py::arg("a"), py::arg("b"))
      .def("matrix", &SEKernel::matrix, py::arg("A"), py::arg("B"))
      .def("gradient", &SEKernel::gradient, py::arg("a"), py::arg("b"))
      .def(py::pickle([](const SEKernel& k) { return py::make_tuple(k.length_scales(), k.signal_std()); },
                      [](const py::tuple& t) { return SEKernel(t[0].cast<Eigen::VectorXd>(), t[1].cast<double>()); }));

  py::class_<gpsafe::JitterPolicy>(m, "JitterPolicy")
      .def(py::init<>())
      .def_readwrite("first", &gpsafe::JitterPolicy::first)
      .def_readwrite("factor", &gpsafe::JitterPolicy::factor)
      .def_readwrite("max", &gpsafe::JitterPolicy::max)
      .def_readwrite("min_pivot_rel", &gpsafe::JitterPolicy::min_pivot_rel);

  py::class_<StructuredGP>(m, "StructuredGP",
                           "Exact GP with a structured SE kernel. Threading: calls hold the GIL; a running "
                           "run_episode reads the GP without it, and fit/add/remove/refactor/set_log_params "
                           "raise ConcurrentUseError until it has finished.")
      .def(py::init<std::vector<SEKernel>, double, bool, gpsafe::JitterPolicy>(), py::arg("parts"),
           py::arg("noise_std"), py::arg("weighted"), py::arg("jitter") = gpsafe::JitterPolicy{})
      .def_property_readonly("dim", &StructuredGP::dim)
      .def_property_readonly("n_parts", &StructuredGP::n_parts)
      .def_property_readonly("weighted", &StructuredGP::weighted)
      .def_property_readonly("size", &StructuredGP::size)
      .def_property_readonly("noise_std", &StructuredGP::noise_std)
      .def_property_readonly("jitter", &StructuredGP::jitter)
      .def_property_readonly("parts", &StructuredGP::parts)
      .def_property_readonly("X", &StructuredGP::X)
      .def_property_readonly("W", &StructuredGP::W)
      .def_property_readonly("y", &StructuredGP::y)
      .def_property_readonly("factor", &StructuredGP::factor,
                             "Lower Cholesky factor L of K + (noise^2 + jitter) I, as the posterior uses it")
      .def_property_readonly("alpha", &StructuredGP::alpha_vector, "K^-1 y, as the posterior mean uses it")
      .def_property_readonly("n_params", &StructuredGP::n_params)
      .def("log_params", &StructuredGP::log_params)
      .def("set_log_params", &StructuredGP::set_log_params, py::arg("theta"))
      .def("fit", &StructuredGP::fit, py::arg("X"), py::arg("W"), py::arg("y"))
      .def("add", &StructuredGP::add, py::arg("x"), py::arg("w"), py::arg("y"))
      .def("remove", &StructuredGP::remove, py::arg("i"))
      .def("refactor", &StructuredGP::refactor)
      .def(
          "set_budget",
          [](StructuredGP& gp, int budget, const std::string& policy) {
            gp.set_budget(budget, budget_policy_of(policy));
          },
          py::arg("budget"), py::arg("policy") = "oldest",
          "At most `budget` points (0: unbounded); an add at the budget first drops the 'oldest' point or "
          "the stored point most correlated with the new one ('nearest'). O(budget^2) per add.")
      .def_property_readonly("budget", &StructuredGP::budget)
      .def_property_readonly("budget_policy",
                             [](const StructuredGP& gp) { return budget_policy_name(gp.budget_policy()); })
      .def_property_readonly("evicted", &StructuredGP::evicted)
      .def_property_readonly("capacity", &StructuredGP::capacity)
      .def("reserve", &StructuredGP::reserve_points, py::arg("n"),
           "Storage for n points: adds up to n never reallocate.")
      .def(
          "predict",
          [](const StructuredGP& gp, const Eigen::Ref<const RowMatrixXd>& X, const Eigen::Ref<const RowMatrixXd>& W,
             bool want_var, bool want_cov) {
            Eigen::VectorXd mean, var;
            Eigen::MatrixXd cov;
            gp.predict(X, W, mean, want_var ? &var : nullptr, want_cov ? &cov : nullptr);
            return py::make_tuple(mean, want_var ? py::cast(var) : py::none(), want_cov ? py::cast(cov) : py::none());
          },
          py::arg("X"), py::arg("W"), py::arg("return_var") = false, py::arg("return_cov") = false)
      .def(
          "predict_one",
          [](const StructuredGP& gp, const Eigen::Ref<const Eigen::VectorXd>& x,
             const Eigen::Ref<const Eigen::VectorXd>& w) {
            double mean = 0, var = 0;
            gp.predict_one(x, w, mean, var);
            return py::make_tuple(mean, var);
          },
          py::arg("x"), py::arg("w"))
      .def(
          "parts_posterior",
          [](const StructuredGP& gp, const Eigen::Ref<const Eigen::VectorXd>& x) {
            Eigen::VectorXd mean;
            Eigen::MatrixXd cov;
            gp.parts_posterior(x, mean, cov);
            return py::make_tuple(mean, cov);
          },
          py::arg("x"))
      .def("same_posterior_covariance", &StructuredGP::same_posterior_covariance, py::arg("other"),
           "Whether parts_posterior gives this GP and other the same covariance at every x, to the bit "
           "(same kernels, inputs, weights and factor; the targets may differ): an episode shares the solve")
      .def("log_marginal_likelihood", &StructuredGP::log_marginal_likelihood)
      .def("lml_gradient", &StructuredGP::lml_gradient)
      .def(py::pickle(&gp_state, &gp_from_state));

  py::class_<CompiledFunction, std::shared_ptr<CompiledFunction>>(
      m, "CompiledFunction",
      "A CasADi-generated C function. One work buffer: a call while another thread calls it (e.g. a "
      "running episode) raises ConcurrentUseError.")
      .def(py::init<const std::string&, const std::string&>(), py::arg("library"), py::arg("name"))
      .def_property_readonly("name", &CompiledFunction::name)
      .def_property_readonly("n_in", &CompiledFunction::n_in)
      .def_property_readonly("n_out", &CompiledFunction::n_out)
      .def("numel_in", &CompiledFunction::numel_in)
      .def("numel_out", &CompiledFunction::numel_out)
      .def("__call__", &call_function, py::arg("args"));

  py::class_<gpsafe::CvodeOptions>(m, "CvodeOptions")
      .def(py::init<>())
      .def_readwrite("rtol", &gpsafe::CvodeOptions::rtol)
      .def_readwrite("atol", &gpsafe::CvodeOptions::atol)
      .def_readwrite("max_steps", &gpsafe::CvodeOptions::max_steps)
      .def_readwrite("max_step", &gpsafe::CvodeOptions::max_step)
      .def_readwrite("bdf", &gpsafe::CvodeOptions::bdf);

  py::class_<CvodePlant>(m, "CvodePlant",
                         "CVODE on a compiled right-hand side. One integrator state: while a run_episode "
                         "holds it, any call from another thread raises ConcurrentUseError.")
      .def(py::init([](std::shared_ptr<CompiledFunction> rhs, std::shared_ptr<CompiledFunction> jac,
                       const Eigen::VectorXd& params, gpsafe::CvodeOptions options) {
             return std::make_unique<CvodePlant>(std::move(rhs), std::move(jac), params, options);
           }),
           py::arg("rhs"), py::arg("jac_x"), py::arg("params"), py::arg("options") = gpsafe::CvodeOptions{})
      .def_property_readonly("n_states", &CvodePlant::n_states)
      .def_property_readonly("n_inputs", &CvodePlant::n_inputs)
      .def_property_readonly("t", &CvodePlant::t)
      .def_property_readonly("x", &CvodePlant::x)
      .def_property_readonly("steps", &CvodePlant::steps)
      .def_property("params", &CvodePlant::params, &CvodePlant::set_params)
      .def("reset", &CvodePlant::reset, py::arg("x0"), py::arg("t0") = 0.0)
      .def("advance", &CvodePlant::advance, py::arg("u"), py::arg("dt"))
      .def("xdot", &CvodePlant::xdot, py::arg("x"), py::arg("u"));

  py::class_<gpsafe::EpisodeLog>(m, "EpisodeLog")
      .def_readonly("t", &gpsafe::EpisodeLog::t)
      .def_readonly("x", &gpsafe::EpisodeLog::x)
      .def_readonly("x_measured", &gpsafe::EpisodeLog::x_measured)
      .def_readonly("u_command", &gpsafe::EpisodeLog::u_command)
      .def_readonly("u_applied", &gpsafe::EpisodeLog::u_applied)
      .def_readonly("diagnostics", &gpsafe::EpisodeLog::diagnostics)
      .def_readonly("controller_state", &gpsafe::EpisodeLog::controller_state)
      .def_readonly("learned", &gpsafe::EpisodeLog::learned)
      .def_readonly("seconds", &gpsafe::EpisodeLog::seconds);

  m.def(
      "run_episode",
      [](CvodePlant& plant, const CompiledFunction& policy, const CompiledFunction* fault, const py::sequence& gps,
         const Eigen::VectorXd& x0, double t0, double dt, int steps, const RowMatrixXd& noise,
         const Eigen::VectorXd& s0, const CompiledFunction* learn, int fault_substeps) {
        // Own a reference to every GP while the GIL is released (the list may change meanwhile);
        // plant, policy, fault and learn are held by this call's arguments.
        std::vector<py::object> owned;
        std::vector<StructuredGP*> raw;
        const auto count = py::len(gps);
        owned.reserve(count);
        raw.reserve(count);
        for (const auto& item : gps) {
          owned.push_back(py::reinterpret_borrow<py::object>(item));
          raw.push_back(owned.back().cast<StructuredGP*>());
        }
        py::gil_scoped_release release;
        return gpsafe::run_episode(plant, policy, fault, raw, x0, t0, dt, steps, noise, s0, learn, fault_substeps);
      },
      "Run a closed-loop episode in C++ without the GIL. Holds the plant and the GPs for the whole run (the GPs "
      "exclusively when learn is given): a conflicting call from another thread raises ConcurrentUseError; Ctrl-C "
      "is polled every 64 steps. s0: initial controller state (empty for a policy (x, t, g)); learn: None or "
      "(x, t, s, u_prev) -> (flags, points); fault_substeps: 1 holds the fault model's output over the step, N > 1 "
      "advances the plant N sub-steps of dt / N with the fault at each sub-step's midpoint.",
      py::arg("plant"), py::arg("policy"), py::arg("fault"), py::arg("gps"), py::arg("x0"), py::arg("t0"),
      py::arg("dt"), py::arg("steps"), py::arg("noise"), py::arg("s0") = Eigen::VectorXd(), py::arg("learn") = nullptr,
      py::arg("fault_substeps") = 1);
}
