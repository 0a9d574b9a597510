// ProxSuite's dense solver behind a C ABI, for the embedded QP comparison (biped_slide.bench.embedded_qp).
//
// Hand-written; compiled at benchmark time against the headers that ship in the proxsuite wheel and the Eigen
// headers that ship in the casadi wheel.  The settings are those of biped_slide.controller.solvers.ProxSuiteSolver.
#include <proxsuite/proxqp/dense/dense.hpp>

namespace {
using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor>;
using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1>;
using MapM = Eigen::Map<const Mat>;
using MapV = Eigen::Map<const Vec>;

struct Shim {
    proxsuite::proxqp::dense::QP<double> qp;
    int n, n_eq, n_in;
    bool ready = false;
    Shim(int n_, int n_eq_, int n_in_) : qp(n_, n_eq_, n_in_, true), n(n_), n_eq(n_eq_), n_in(n_in_)
    {
        auto &st = qp.settings;
        st.eps_abs = 1e-9;
        st.eps_rel = 0.0;
        st.max_iter = 200;
        st.max_iter_in = 200;
        st.eps_primal_inf = 1e-12;
        st.eps_dual_inf = 1e-12;
    }
};
}  // namespace

extern "C" {
void *bs_prox_new(int n, int n_eq, int n_in) { return new Shim(n, n_eq, n_in); }

void bs_prox_free(void *p) { delete static_cast<Shim *>(p); }

// prob = {H, g, A, b, C, l, u, lower, upper} (column-major); warm: update and warm-start from the last result.
// Returns 0 when solved, 1 otherwise; x (n) and the iterations are written.
int bs_prox_solve(void *p, const double *const *prob, int warm, double *x, int *iterations)
{
    using namespace proxsuite::proxqp;
    Shim *s = static_cast<Shim *>(p);
    const int n = s->n, ne = s->n_eq, ni = s->n_in;
    MapM H(prob[0], n, n), A(prob[2], ne, n), C(prob[4], ni, n);
    MapV g(prob[1], n), b(prob[3], ne), l(prob[5], ni), u(prob[6], ni), lo(prob[7], n), hi(prob[8], n);
    if (!warm || !s->ready) {
        s->qp.settings.initial_guess = InitialGuessStatus::EQUALITY_CONSTRAINED_INITIAL_GUESS;
        s->qp.init(Mat(H), Vec(g), Mat(A), Vec(b), Mat(C), Vec(l), Vec(u), Vec(lo), Vec(hi));
        s->ready = true;
    } else {
        s->qp.settings.initial_guess = InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
        s->qp.update(proxsuite::nullopt, proxsuite::nullopt, Mat(A), Vec(b), Mat(C), Vec(l), Vec(u), proxsuite::nullopt,
                     proxsuite::nullopt, false);
    }
    s->qp.solve();
    for (int i = 0; i < n; ++i) x[i] = s->qp.results.x[i];
    *iterations = int(s->qp.results.info.iter);
    bool ok = s->qp.results.info.status == QPSolverOutput::PROXQP_SOLVED;
    if (!ok) s->ready = false;
    return ok ? 0 : 1;
}
}
