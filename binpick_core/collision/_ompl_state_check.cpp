// OMPL calls the exact filter's compiled kernel directly, without Python in between
// (binpick_core/collision/compiled_check.py has the design, the guards and the fallback).
//
// No OMPL header is needed: the ompl wheel's libompl.so exports
//   ompl::base::SpaceInformation::setStateValidityChecker(const std::function<bool(const State*)>&)
// which wraps the function in OMPL's own checker. We look the setter up with dlsym in the already loaded
// library and hand it a functor; ompl::base::State is only forward-declared. The SpaceInformation* and the
// states' addresses come from ompl's Python objects through nanobind, which works only when this module
// shares the ompl module's nanobind internals (same nanobind ABI, -D_GLIBCXX_USE_CXX11_ABI=0): checked by
// `owns`. A RealVectorStateSpace state is read as [vtable pointer, double* values]; a CompoundStateSpace state
// (continuous joints as SO2, binpick_core/collision/joint_space.py) as [vtable pointer, State** components], its
// RealVector component as above and an SO2 component as [vtable pointer, double value], gathered into q by the
// layout `set_layout` gives. Both checked at install time by compiled_check.py (values written through ompl's
// Python API, read back through `read_values`).

#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <dlfcn.h>

#include <cstdint>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace nb = nanobind;

namespace ompl { namespace base { class State; } }

namespace {

using StateFn = std::function<bool(const ompl::base::State *)>;
using Setter = void (*)(void *, const StateFn &);  // a member function: `this` first (Itanium C++ ABI)

// The numba @cfunc (binpick_core/collision/state_kernel.py): q, then each packed array as (pointer, length),
// then out[2] = (flagged pairs, unknown cells). Returns 0 free, 1 colliding, 2 needs coal (Python).
using Kernel = int32_t (*)(const double *, int64_t,
                           const void *, int64_t, const void *, int64_t, const void *, int64_t,
                           const void *, int64_t, const void *, int64_t, const void *, int64_t,
                           const void *, int64_t, const void *, int64_t, const void *, int64_t, int64_t *);
constexpr int N_ARRAYS = 9;

struct Shared {
    Kernel kernel = nullptr;
    const void *arr[N_ARRAYS] = {};
    int64_t len[N_ARRAYS] = {};
    int64_t *out = nullptr;  // (flagged, unknown), read by the Python finish
    double *qbuf = nullptr;  // the state handed to the Python finish
    int64_t nq = 0;
    size_t values_offset = 8;
    uint64_t calls = 0;
    nb::object finish;  // () -> bool colliding, reads qbuf and out
    nb::object error;   // a Python exception raised by finish, until it surfaces
    std::vector<int32_t> comp, index;  // compound states: q[i] is component comp[i]'s value index[i] (-1: SO2's)
    std::vector<double> gathered;      // q of a compound state

    const double *values(const ompl::base::State *s) {
        const char *p = reinterpret_cast<const char *>(s) + values_offset;
        if (comp.empty()) return *reinterpret_cast<const double *const *>(p);
        const char *const *parts = *reinterpret_cast<const char *const *const *>(p);
        for (size_t i = 0; i < comp.size(); ++i) {
            const char *c = parts[comp[i]] + values_offset;
            gathered[i] = index[i] < 0 ? *reinterpret_cast<const double *>(c)
                                       : (*reinterpret_cast<const double *const *>(c))[index[i]];
        }
        return gathered.data();
    }

    bool valid(const ompl::base::State *s) {
        ++calls;
        const double *q = values(s);
        int32_t r = kernel(q, nq, arr[0], len[0], arr[1], len[1], arr[2], len[2], arr[3], len[3], arr[4], len[4],
                           arr[5], len[5], arr[6], len[6], arr[7], len[7], arr[8], len[8], out);
        if (r == 0) return true;
        if (r == 1) return false;
        std::memcpy(qbuf, q, sizeof(double) * nq);
        PyGILState_STATE g = PyGILState_Ensure();  // (solve may or may not have released it)
        PyObject *res = PyObject_CallNoArgs(finish.ptr());
        int colliding = res ? PyObject_IsTrue(res) : -1;
        Py_XDECREF(res);
        if (colliding < 0) {
            // Surfaces from solve(): nanobind's dispatcher in the ompl module restores the Python error.
            nb::python_error e;
            PyGILState_Release(g);
            throw e;
        }
        PyGILState_Release(g);
        return colliding == 0;
    }
};

void *symbol(const std::string &lib, const std::string &name, std::string &why) {
    void *h = dlopen(lib.c_str(), RTLD_NOW | RTLD_NOLOAD);
    if (!h) {
        why = "libompl not loaded from " + lib;
        return nullptr;
    }
    void *f = dlsym(h, name.c_str());
    dlclose(h);  // (RTLD_NOLOAD took a reference; the library stays loaded by the ompl module)
    if (!f) why = "libompl does not export " + name;
    return f;
}

class StateCheck {
public:
    StateCheck(const std::string &lib, const std::string &setter_symbol, size_t values_offset) {
        std::string why;
        setter_ = reinterpret_cast<Setter>(symbol(lib, setter_symbol, why));
        if (!setter_) throw std::runtime_error(why);
        s_ = std::make_shared<Shared>();
        s_->values_offset = values_offset;
    }

    void bind(uintptr_t kernel, const std::vector<uintptr_t> &arrays, const std::vector<int64_t> &lengths,
              uintptr_t out, uintptr_t qbuf, int64_t nq, nb::object finish) {
        if (arrays.size() != N_ARRAYS || lengths.size() != N_ARRAYS)
            throw std::invalid_argument("bind: expected 9 arrays and 9 lengths");
        s_->kernel = reinterpret_cast<Kernel>(kernel);
        for (int i = 0; i < N_ARRAYS; ++i) {
            s_->arr[i] = reinterpret_cast<const void *>(arrays[i]);
            s_->len[i] = lengths[i];
        }
        s_->out = reinterpret_cast<int64_t *>(out);
        s_->qbuf = reinterpret_cast<double *>(qbuf);
        s_->nq = nq;
        s_->finish = std::move(finish);
    }

    // Compound states (empty: a RealVector state): per q index its component and index in it (-1: an SO2).
    void set_layout(const std::vector<int32_t> &comp, const std::vector<int32_t> &index) {
        if (comp.size() != index.size()) throw std::invalid_argument("set_layout: one (component, index) per joint");
        s_->comp = comp;
        s_->index = index;
        s_->gathered.assign(comp.size(), 0.0);
    }

    void install(nb::handle si) {
        if (!s_->kernel) throw std::runtime_error("install: bind first");
        std::shared_ptr<Shared> s = s_;
        setter_(object(si, "N4ompl4base16SpaceInformationE"),
                StateFn([s](const ompl::base::State *st) { return s->valid(st); }));
    }

    uint64_t calls() const { return s_->calls; }

    // The state's values through the layout the functor uses (the install-time self-test).
    std::vector<double> read_values(nb::handle state, int64_t n) const {
        const void *p = object(state, nullptr);
        if (nb::type_size(state.type()) < s_->values_offset + sizeof(double *))
            throw std::runtime_error("state type smaller than the layout");
        const double *v = s_->values(static_cast<const ompl::base::State *>(p));
        return std::vector<double>(v, v + n);
    }

    static void *object(nb::handle h, const char *type_name) {
        if (!nb::inst_check(h))
            throw std::runtime_error("not a nanobind instance of these internals (nanobind ABI differs from ompl's)");
        if (type_name && std::strcmp(nb::type_info(h.type()).name(), type_name) != 0)
            throw std::runtime_error(std::string("expected C++ type ") + type_name + ", got " +
                                     nb::type_info(h.type()).name());
        return nb::inst_ptr<void>(h);
    }

private:
    Setter setter_ = nullptr;
    std::shared_ptr<Shared> s_;
};

}  // namespace

NB_MODULE(_ompl_state_check, m) {
    m.doc() = "OMPL state validity through the exact filter's compiled kernel (see compiled_check.py)";
    m.def("owns", [](nb::handle h) { return nb::inst_check(h); },
          "True when h is a nanobind instance these internals know (ompl's objects: shared internals)");
    m.def("cpp_type", [](nb::handle h) { return std::string(nb::type_info(h.type()).name()); },
          "mangled C++ type name of a nanobind instance");
    nb::class_<StateCheck>(m, "StateCheck")
        .def(nb::init<const std::string &, const std::string &, size_t>(), nb::arg("lib"), nb::arg("setter"),
             nb::arg("values_offset"))
        .def("bind", &StateCheck::bind)
        .def("set_layout", &StateCheck::set_layout)
        .def("install", &StateCheck::install, "si.setStateValidityChecker(<compiled functor>)")
        .def("read_values", &StateCheck::read_values)
        .def_prop_ro("calls", &StateCheck::calls, "state validity checks so far (all installs of this object)");
}
