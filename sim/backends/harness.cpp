// siftrtl stream harness (sim/backends/harness.cpp): the Verilator side of sim.backends.simulate.
//
// The event loop of sim/backends/__init__.py's docstring, written once here and once in Python in
// sim/backends/pysim.py. sim/backends/verilator.py fills each "//@@ NAME" line with the code of the
// plan's streams, monitors and clocks (C++ statements that name the Vtop ports), so the file depends on
// the design's port names, widths and domains only, never on the data: one build serves every run.
#include "Vtop.h"
#include "verilated.h"
#ifdef SIFTRTL_TRACE
#include "verilated_vcd_c.h"
#endif
#include <chrono>
#include <ctime>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

static inline uint64_t splitmix64(uint64_t &s) {
    uint64_t z = (s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}
static std::vector<uint32_t> load(const std::string &path) {
    std::vector<uint32_t> v;
    FILE *f = fopen(path.c_str(), "rb");
    if (!f) { perror(path.c_str()); exit(2); }
    fseek(f, 0, SEEK_END); long n = ftell(f); fseek(f, 0, SEEK_SET);
    v.resize(n / 4);
    if (n && fread(v.data(), 4, n / 4, f) != (size_t)(n / 4)) { perror(path.c_str()); exit(2); }
    fclose(f);
    return v;
}
template <typename T> static void save(const std::string &path, const std::vector<T> &v) {
    FILE *f = fopen(path.c_str(), "wb");
    if (!f) { perror(path.c_str()); exit(2); }
    if (!v.empty()) fwrite(v.data(), sizeof(T), v.size(), f);
    fclose(f);
}
static std::vector<uint64_t> load64(const std::string &path) {
    std::vector<uint32_t> w = load(path);
    std::vector<uint64_t> v(w.size() / 2);
    for (size_t k = 0; k < v.size(); ++k) v[k] = (uint64_t)w[2 * k] | ((uint64_t)w[2 * k + 1] << 32);
    return v;
}
static uint64_t rd(FILE *f) {
    unsigned long long x;
    if (fscanf(f, "%llu", &x) != 1) { fprintf(stderr, "bad params.txt\n"); exit(2); }
    return x;
}
// A source presents item idx until it is taken (holding); a timed source (a camera) presents item idx
// for exactly the one cycle that ends with edge times[idx] of its domain, taken or not (refused counts
// the ones that met a low ready).
struct Src { std::vector<uint32_t> data; std::vector<uint64_t> times; uint64_t n = 0, idx = 0, rng = 0, refused = 0;
             bool holding = false, timed = false; };
struct Snk { std::vector<uint32_t> data; std::vector<uint64_t> cyc; uint64_t count = 0, got = 0, idle = 0,
             rng = 0; bool done = false, ready = false, xfer = false; };
struct Mon { std::vector<uint32_t> data; };
//@@ COUNTS
int main(int argc, char **argv) {
    if (argc < 2) { fprintf(stderr, "usage: %s RUNDIR [VCD]\n", argv[0]); return 2; }
    std::string dir = argv[1];
    VerilatedContext *ctxp = new VerilatedContext;
    Vtop *top = new Vtop{ctxp};
    // A run killed with its parent (SIGKILL, no chance to clean up) must not keep simulating: the loop
    // checks now and then that the parent is still the one that started it.
    const pid_t parent = getppid();
#ifdef SIFTRTL_TRACE
    ctxp->traceEverOn(true);
    VerilatedVcdC *tfp = new VerilatedVcdC;
    top->trace(tfp, 99);
    std::string vcd_path = argc > 2 ? argv[2] : (dir + "/trace.vcd");
    tfp->open(vcd_path.c_str());
    if (!tfp->isOpen()) { fprintf(stderr, "cannot open the VCD file %s\n", vcd_path.c_str()); return 4; }
    const bool trace = true;
#else
    const bool trace = false;
#endif
    FILE *pf = fopen((dir + "/params.txt").c_str(), "r");
    if (!pf) { perror("params.txt"); return 2; }
    uint64_t nd = rd(pf);
    if (nd != D) { fprintf(stderr, "params.txt: %llu domains, harness built for %d\n",
                           (unsigned long long)nd, (int)D); return 2; }
    uint64_t phase[D], half[D], nxt[D], fall[D], cyc[D];
    bool R[D], F[D];
    for (int d = 0; d < D; ++d) { phase[d] = rd(pf); half[d] = rd(pf); nxt[d] = phase[d];
                                  fall[d] = UINT64_MAX; cyc[d] = 0; }
    uint64_t max_cycles = rd(pf), quiet = rd(pf), reset_cycles = rd(pf), gap_thr = rd(pf),
             stall_thr = rd(pf), every = rd(pf);
    // the VCD window [vcd_lo, vcd_hi) in femtoseconds, and the size at which a VCD run gives up
    uint64_t vcd_lo = rd(pf), vcd_hi = rd(pf), vcd_limit = rd(pf);
    (void)vcd_lo; (void)vcd_hi; (void)vcd_limit;
    Src src[NIN > 0 ? NIN : 1];
    Snk snk[NOUT > 0 ? NOUT : 1];
    Mon mon[NMON > 0 ? NMON : 1];
    for (int i = 0; i < NIN; ++i) { src[i].n = rd(pf); src[i].rng = rd(pf); src[i].timed = rd(pf);
                                    src[i].data = load(dir + "/in" + std::to_string(i) + ".bin");
                                    if (src[i].timed) src[i].times = load64(dir + "/in" + std::to_string(i) + ".times"); }
    for (int j = 0; j < NOUT; ++j) { snk[j].count = rd(pf); snk[j].rng = rd(pf); }
    fclose(pf);
    { FILE *mf = fopen((dir + "/started").c_str(), "w"); if (mf) fclose(mf); }
    (void)gap_thr; (void)stall_thr; (void)every; (void)quiet; (void)half; (void)F; (void)fall; (void)mon;
    // initial state: the post-edge update of every domain at time 0
    for (int d = 0; d < D; ++d) R[d] = true;
//@@ UPDATE_AT_0
    ctxp->time(0); top->eval();
#ifdef SIFTRTL_TRACE
    uint64_t dumps = 0;
    auto dump = [&](uint64_t at) {
        if (at < vcd_lo || at >= vcd_hi) return true;
        tfp->dump(at);
        if ((++dumps & 0xFFFF) == 0 && vcd_limit != UINT64_MAX) {
            struct stat st;
            if (stat(vcd_path.c_str(), &st) == 0 && (uint64_t)st.st_size > vcd_limit) return false;
        }
        return true;
    };
    dump(0);
#endif
    const char *stop = nullptr;
    uint64_t t = 0, spins = 0;
    auto t0 = std::chrono::steady_clock::now();
    std::clock_t c0 = std::clock();
    for (;;) {
        t = UINT64_MAX;
        for (int d = 0; d < D; ++d) { if (nxt[d] < t) t = nxt[d]; if (trace && fall[d] < t) t = fall[d]; }
        bool any_r = false;
        for (int d = 0; d < D; ++d) { R[d] = nxt[d] == t; F[d] = fall[d] == t; any_r |= R[d];
                                      if (F[d]) fall[d] = UINT64_MAX; }
        ctxp->time(t);
        if (!any_r) {   // a falling edge alone (tracing builds only)
//@@ FALL
            top->eval();
#ifdef SIFTRTL_TRACE
            if (!dump(t)) { stop = "vcd_limit"; break; }
#endif
            continue;
        }
        // 1. pre-edge sampling
//@@ SAMPLE
        // 2. the edge
//@@ EDGE
        top->eval();
        for (int d = 0; d < D; ++d) if (R[d]) { cyc[d]++; nxt[d] += 2 * half[d]; if (trace) fall[d] = t + half[d]; }
        // 3. stop check
        bool drained = true;
        for (int i = 0; i < NIN; ++i) drained &= src[i].idx == src[i].n;
        bool all_done = true;
//@@ STOP
        if (all_done) stop = "done";
        else for (int d = 0; d < D; ++d) if (cyc[d] >= max_cycles) stop = "max_cycles";
        if (stop) {
#ifdef SIFTRTL_TRACE
            dump(t);
#endif
            break;
        }
        // 4. post-edge update
//@@ UPDATE
        top->eval();
#ifdef SIFTRTL_TRACE
        if (!dump(t)) { stop = "vcd_limit"; break; }
#endif
        if ((++spins & 0xFFFFF) == 0 && getppid() != parent) { fprintf(stderr, "parent gone\n"); return 3; }
    }
    double sim_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    double cpu_s = double(std::clock() - c0) / CLOCKS_PER_SEC;
    std::vector<uint32_t> fin;
//@@ FINAL
    for (int j = 0; j < NOUT; ++j) {
        save(dir + "/out" + std::to_string(j) + ".bin", snk[j].data);
        save(dir + "/out" + std::to_string(j) + ".cyc", snk[j].cyc);
    }
    for (int k = 0; k < NMON; ++k) save(dir + "/mon" + std::to_string(k) + ".bin", mon[k].data);
    FILE *sf = fopen((dir + "/summary.txt").c_str(), "w");
    fprintf(sf, "stop %s\ntime_fs %llu\nsim_s %.9f\ncpu_s %.9f\ncycles", stop, (unsigned long long)t, sim_s,
            cpu_s);
    for (int d = 0; d < D; ++d) fprintf(sf, " %llu", (unsigned long long)cyc[d]);
    fprintf(sf, "\nrefused");
    for (int i = 0; i < NIN; ++i) fprintf(sf, " %llu", (unsigned long long)src[i].refused);
    fprintf(sf, "\nfinal");
    for (uint32_t v : fin) fprintf(sf, " %u", v);
    fprintf(sf, "\n");
    fclose(sf);
#ifdef SIFTRTL_TRACE
    tfp->close();
#endif
    top->final();
    delete top;
    delete ctxp;
    return 0;
}
