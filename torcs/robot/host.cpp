/*
 * pernnbot: host.cpp -- load and forward to a stock TORCS robot module.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "host.h"

#include <dlfcn.h>
#include <setjmp.h>
#include <signal.h>
#include <string.h>

namespace {

/* A stock robot can fault on states it never meets when it drives itself (berniw: after a
 * policy has spun the car into a wall and it stands still, inside its own code). The fault is
 * turned into a return from drive() with sigsetjmp/siglongjmp: no destructor of the faulting
 * frames runs and the robot's state is then unknown, which is why it is never called again. */
sigjmp_buf g_fault_jmp;
volatile sig_atomic_t g_in_robot = 0;
const int kFaults[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL};
struct sigaction g_previous[sizeof(kFaults) / sizeof(kFaults[0])];

void onFault(int sig) {
    if (g_in_robot) {
        g_in_robot = 0;
        siglongjmp(g_fault_jmp, sig);
    }
    signal(sig, SIG_DFL); /* not inside the hosted robot: crash as before */
    raise(sig);
}

void installFaultHandlers() {
    static bool installed = false;
    if (installed) return;
    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = onFault;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_NODEFER;
    for (size_t i = 0; i < sizeof(kFaults) / sizeof(kFaults[0]); i++) {
        sigaction(kFaults[i], &sa, &g_previous[i]);
    }
    installed = true;
}

}  // namespace

HostedRobot::~HostedRobot() {
    /* The module stays loaded: TORCS may share it with opponent cars, and its static
     * destructors must not run before the race engine is done with it. */
}

bool HostedRobot::load(const std::string &lib, const std::string &module, int index,
                       std::string &error) {
    handle_ = dlopen(lib.c_str(), RTLD_NOW | RTLD_GLOBAL);
    if (!handle_) {
        const char *e = dlerror();
        error = "dlopen " + lib + ": " + (e ? e : "unknown error");
        return false;
    }
    tfModInfo entry = (tfModInfo)dlsym(handle_, module.c_str());
    if (!entry) {
        error = "no entry function '" + module + "' in " + lib;
        return false;
    }
    /* The race engine hands modules an array of MAX_MOD_ITF entries, zeroed. */
    tModInfo info[MAX_MOD_ITF + 1];
    memset(info, 0, sizeof(info));
    if (entry(info) != 0) {
        error = "entry function of " + module + " failed";
        return false;
    }
    for (int i = 0; i < MAX_MOD_ITF; i++) {
        if (info[i].name != NULL && info[i].index == index && info[i].fctInit != NULL) {
            if (info[i].fctInit(index, &itf_) != 0 || itf_.rbDrive == NULL) {
                error = "init of " + module + " index " + std::to_string(index) + " failed";
                return false;
            }
            index_ = index;
            return true;
        }
    }
    error = "module " + module + " has no robot with index " + std::to_string(index);
    return false;
}

void HostedRobot::newTrack(tTrack *track, void *carHandle, void **carParmHandle,
                           tSituation *s) {
    if (itf_.rbNewTrack) itf_.rbNewTrack(index_, track, carHandle, carParmHandle, s);
}

void HostedRobot::newRace(tCarElt *car, tSituation *s) {
    if (itf_.rbNewRace) itf_.rbNewRace(index_, car, s);
}

int HostedRobot::drive(tCarElt *car, tSituation *s) {
    if (!itf_.rbDrive || crashed_) return crashed_;
    installFaultHandlers();
    const int sig = sigsetjmp(g_fault_jmp, 1); /* 1: restore the signal mask on the jump */
    if (sig != 0) {
        crashed_ = sig;
        return sig;
    }
    g_in_robot = 1;
    itf_.rbDrive(index_, car, s);
    g_in_robot = 0;
    return 0;
}

int HostedRobot::pitCmd(tCarElt *car, tSituation *s) {
    if (crashed_) return ROB_PIT_IM;
    return itf_.rbPitCmd ? itf_.rbPitCmd(index_, car, s) : ROB_PIT_IM;
}

void HostedRobot::endRace(tCarElt *car, tSituation *s) {
    if (!crashed_ && itf_.rbEndRace) itf_.rbEndRace(index_, car, s);
}

void HostedRobot::shutdown() {
    if (!shut_ && !crashed_ && itf_.rbShutdown) itf_.rbShutdown(index_);
    shut_ = true;
}
