/*---------------------------------------------------------------------------*\
    slosh-bench: lockstep coupling of interFoam with an external process
    (see sloshFifoCouple.H).
\*---------------------------------------------------------------------------*/
#include "sloshFifoCouple.H"
#include "addToRunTimeSelectionTable.H"
#include "volFields.H"
#include "surfaceFields.H"
#include "uniformDimensionedFields.H"
#include "wallFvPatch.H"
#include <cstdlib>
#include <cstring>

namespace Foam
{
namespace functionObjects
{
    defineTypeNameAndDebug(sloshFifoCouple, 0);
    addToRunTimeSelectionTable(functionObject, sloshFifoCouple, dictionary);
}
}


Foam::functionObjects::sloshFifoCouple::sloshFifoCouple
(
    const word& name,
    const Time& runTime,
    const dictionary& dict
)
:
    fvMeshFunctionObject(name, runTime, dict),
    fifoDir_(runTime.globalPath()),
    gz_(9.81),
    CofR_(Zero),
    alphaName_("alpha.water"),
    rhoWater_(1000),
    pRef_(1e5),
    out_(nullptr),
    in_(nullptr),
    k_(0),
    stopped_(false)
{
    read(dict);
    // the exchange at the start time gives the initial acceleration
    exchange();
}


Foam::functionObjects::sloshFifoCouple::~sloshFifoCouple()
{
    end();
}


bool Foam::functionObjects::sloshFifoCouple::read(const dictionary& dict)
{
    fvMeshFunctionObject::read(dict);
    if (dict.found("fifoDir"))
    {
        fifoDir_ = fileName(dict.get<fileName>("fifoDir")).expand();
    }
    gz_ = dict.lookupOrDefault<scalar>("gz", 9.81);
    CofR_ = dict.lookupOrDefault<vector>("CofR", vector::zero);
    alphaName_ = dict.lookupOrDefault<word>("alpha", "alpha.water");
    rhoWater_ = dict.lookupOrDefault<scalar>("rhoWater", 1000);
    pRef_ = dict.lookupOrDefault<scalar>("pRef", 1e5);
    return true;
}


void Foam::functionObjects::sloshFifoCouple::setAcceleration(const scalar a)
{
    auto& g = const_cast<uniformDimensionedVectorField&>
    (
        time_.lookupObject<uniformDimensionedVectorField>("g")
    );
    g.value() = vector(-a, 0, -gz_);
    const_cast<volScalarField&>
    (
        mesh_.lookupObject<volScalarField>("gh")
    ) = (g & mesh_.C());
    const_cast<surfaceScalarField&>
    (
        mesh_.lookupObject<surfaceScalarField>("ghf")
    ) = (g & mesh_.Cf());
}


void Foam::functionObjects::sloshFifoCouple::exchange()
{
    if (stopped_)
    {
        return;
    }
    const volScalarField& p = mesh_.lookupObject<volScalarField>("p");
    const volScalarField& alpha = mesh_.lookupObject<volScalarField>(alphaName_);
    const volScalarField& rho = mesh_.lookupObject<volScalarField>("rho");
    const volVectorField& U = mesh_.lookupObject<volVectorField>("U");

    vector F(Zero), M(Zero);
    scalar Wx = 0;
    forAll(mesh_.boundary(), patchi)
    {
        const fvPatch& pp = mesh_.boundary()[patchi];
        if (!isA<wallFvPatch>(pp))
        {
            continue;
        }
        const vectorField fp((p.boundaryField()[patchi] - pRef_)*pp.Sf());
        F += sum(fp);
        M += sum((pp.Cf() - CofR_) ^ fp);
        Wx += sum(alpha.boundaryField()[patchi]*pp.Sf().component(vector::X));
    }
    const scalarField& V = mesh_.V();
    const vectorField& C = mesh_.C();
    const scalarField aV(alpha.primitiveField()*V);
    scalar Sx = rhoWater_*sum(aV*C.component(vector::X));
    scalar Px = rhoWater_*sum(aV*U.primitiveField().component(vector::X));
    scalar KE = 0.5*sum(rho.primitiveField()*magSqr(U.primitiveField())*V);
    scalar PE = gz_*sum(rho.primitiveField()*C.component(vector::Z)*V);
    scalar Vw = sum(aV);
    reduce(F, sumOp<vector>());
    reduce(M, sumOp<vector>());
    reduce(Wx, sumOp<scalar>());
    reduce(Sx, sumOp<scalar>());
    reduce(Px, sumOp<scalar>());
    reduce(KE, sumOp<scalar>());
    reduce(PE, sumOp<scalar>());
    reduce(Vw, sumOp<scalar>());

    char cmd = 'Q';
    scalar a = 0;
    if (Pstream::master())
    {
        if (!out_)
        {
            // same open order as the external side: no deadlock
            out_ = std::fopen((fifoDir_/"fifo_out").c_str(), "w");
            in_ = std::fopen((fifoDir_/"fifo_in").c_str(), "r");
            if (!out_ || !in_)
            {
                FatalErrorInFunction
                    << "cannot open fifo_out / fifo_in in " << fifoDir_
                    << exit(FatalError);
            }
        }
        std::fprintf
        (
            out_,
            "%ld %.12g %.12g %.12g %.12g %.12g %.12g %.12g"
            " %.12g %.12g %.12g %.12g %.14g %.12g\n",
            long(k_), time_.value(), F.x(), F.y(), F.z(), M.x(), M.y(), M.z(),
            Sx, Px, Wx, KE, PE, Vw
        );
        std::fflush(out_);
        char buf[256];
        if (std::fgets(buf, sizeof(buf), in_))
        {
            cmd = buf[0];
            if (cmd == 'A' || cmd == 'W')
            {
                char* end = nullptr;
                a = std::strtod(buf + 1, &end);
                if (end == buf + 1)
                {
                    cmd = 'Q';
                }
            }
            else
            {
                cmd = 'Q';
            }
        }
    }
    label c = label(cmd);
    Pstream::scatter(c);
    Pstream::scatter(a);
    cmd = char(c);
    ++k_;

    if (cmd == 'Q')
    {
        // the external side quit or closed the pipe: end the run cleanly here
        stopped_ = true;
        const_cast<Time&>(time_).stopAt(Time::stopAtControls::saNoWriteNow);
        return;
    }
    setAcceleration(a);
    if (cmd == 'W')
    {
        const_cast<Time&>(time_).writeNow();
    }
}


bool Foam::functionObjects::sloshFifoCouple::execute()
{
    exchange();
    return true;
}


bool Foam::functionObjects::sloshFifoCouple::write()
{
    return true;
}


bool Foam::functionObjects::sloshFifoCouple::end()
{
    if (out_)
    {
        std::fclose(out_);
        std::fclose(in_);
        out_ = in_ = nullptr;
    }
    return true;
}
