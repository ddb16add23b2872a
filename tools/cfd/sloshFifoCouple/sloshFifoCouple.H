/*---------------------------------------------------------------------------*\
    slosh-bench: lockstep coupling of interFoam with an external process.

    A function object (type sloshFifoCouple) for a static mesh in the tank
    frame. At the start and after every time step it writes one line of loads
    and integrals to the named pipe <case>/fifo_out and blocks reading one
    command line from <case>/fifo_in:

        out: k t Fx Fy Fz Mx My Mz Sx Px Wx KE PE Vw
        in : A a      set the tank acceleration a (m/s^2) for the next step
             W a      the same, and write the fields now (a snapshot)
             Q        stop the run (no further step)

    F, M: pressure force and moment (about CofR) of the fluid on the walls,
    p - pRef integrated over every wall patch (N, N m). Sx = rhoWater sum
    alpha x V (liquid first moment), Px = rhoWater sum alpha Ux V (liquid
    momentum relative to the tank), Wx = sum over walls alpha Sf_x (wetted
    wall area weighted by the normal), KE = sum 1/2 rho |U|^2 V, PE = gz sum
    rho z V, Vw = sum alpha V.

    The acceleration enters as the tank-frame body force g = (-a, 0, -gz):
    the function object sets the gravity's value in memory and recomputes gh
    and ghf (hRef = 0), which interFoam otherwise only does for moving meshes.

    Dictionary: fifoDir (default: the case), gz (default 9.81), CofR
    (default (0 0 0)), alpha (alpha.water), rhoWater (1000), pRef (1e5).
\*---------------------------------------------------------------------------*/
#ifndef functionObjects_sloshFifoCouple_H
#define functionObjects_sloshFifoCouple_H

#include "fvMeshFunctionObject.H"
#include <cstdio>

namespace Foam
{
namespace functionObjects
{

class sloshFifoCouple
:
    public fvMeshFunctionObject
{
    fileName fifoDir_;
    scalar gz_;
    vector CofR_;
    word alphaName_;
    scalar rhoWater_;
    scalar pRef_;
    FILE* out_;
    FILE* in_;
    label k_;
    bool stopped_;

    //- Send the current loads, read and apply the next command
    void exchange();

    //- Set g = (-a, 0, -gz) and recompute gh, ghf
    void setAcceleration(const scalar a);

public:

    TypeName("sloshFifoCouple");

    sloshFifoCouple
    (
        const word& name,
        const Time& runTime,
        const dictionary& dict
    );

    virtual ~sloshFifoCouple();

    virtual bool read(const dictionary& dict);
    virtual bool execute();
    virtual bool write();
    virtual bool end();
};

} // End namespace functionObjects
} // End namespace Foam

#endif
