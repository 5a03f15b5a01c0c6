/*
 * fmu_host: the smallest native FMI 2.0 co-simulation host, to show what a non-Python host
 * needs to run a pythonfmu FMU.
 *
 *   fmu_host UNZIPPED_FMU MODEL_IDENTIFIER GUID STEPS H [VR=VALUE ...] -- [VR ...]
 *
 * loads UNZIPPED_FMU/binaries/linux64/MODEL_IDENTIFIER.so with dlopen, instantiates it with the
 * FMU's resources folder, sets the Real inputs VR=VALUE, initialises, takes STEPS steps of H
 * seconds and prints the Real outputs VR after the last step, one "vr=value" per line.
 * Exit codes: 2 dlopen failed (the reason on stderr), 3 instantiation failed, 4 a call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    (void)env; (void)category;
    va_start(args, message);
    fprintf(stderr, "[%s status %d] ", name, (int)status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define LOAD(name)                                                                    \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                               \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 2; }

int main(int argc, char **argv) {
    char path[4096], resources[4096];
    void *lib;
    fmi2Component c;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int steps, i, k, sep = -1;
    double h;
    if (argc < 6) {
        fprintf(stderr, "usage: %s UNZIPPED_FMU MODEL_IDENTIFIER GUID STEPS H [VR=VALUE ...] -- [VR ...]\n", argv[0]);
        return 1;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
    steps = atoi(argv[4]);
    h = atof(argv[5]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 2;
    }
    {
        LOAD(fmi2Instantiate)
        LOAD(fmi2SetupExperiment)
        LOAD(fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationMode)
        LOAD(fmi2SetReal)
        LOAD(fmi2GetReal)
        LOAD(fmi2DoStep)
        LOAD(fmi2Terminate)
        LOAD(fmi2FreeInstance)
        c = fmi2Instantiate("host", fmi2CoSimulation, argv[3], resources, &cb, fmi2False, fmi2True);
        if (!c) {
            fprintf(stderr, "fmi2Instantiate failed\n");
            return 3;
        }
        for (i = 6; i < argc; i++) {
            if (strcmp(argv[i], "--") == 0) { sep = i; break; }
            {
                fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
                fmi2Real v = atof(strchr(argv[i], '=') + 1);
                if (fmi2SetReal(c, &vr, 1, &v) > fmi2Warning) return 4;
            }
        }
        if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning) return 4;
        if (fmi2EnterInitializationMode(c) > fmi2Warning) return 4;
        if (fmi2ExitInitializationMode(c) > fmi2Warning) return 4;
        for (k = 0; k < steps; k++)
            if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) return 4;
        for (i = sep < 0 ? argc : sep + 1; i < argc; i++) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            fmi2Real v;
            if (fmi2GetReal(c, &vr, 1, &v) > fmi2Warning) return 4;
            printf("%u=%.17g\n", (unsigned)vr, v);
        }
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    return 0;
}
