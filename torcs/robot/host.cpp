/*
 * pernnbot: host.cpp -- load and forward to a stock TORCS robot module.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#include "host.h"

#include <dlfcn.h>
#include <string.h>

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

void HostedRobot::drive(tCarElt *car, tSituation *s) {
    if (itf_.rbDrive) itf_.rbDrive(index_, car, s);
}

int HostedRobot::pitCmd(tCarElt *car, tSituation *s) {
    return itf_.rbPitCmd ? itf_.rbPitCmd(index_, car, s) : ROB_PIT_IM;
}

void HostedRobot::endRace(tCarElt *car, tSituation *s) {
    if (itf_.rbEndRace) itf_.rbEndRace(index_, car, s);
}

void HostedRobot::shutdown() {
    if (!shut_ && itf_.rbShutdown) itf_.rbShutdown(index_);
    shut_ = true;
}
