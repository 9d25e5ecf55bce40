// Written by hand (not by gpsafe): a pendulum on a cart, the equations in mass-matrix form
// (der(v) and der(w) appear together in both equations of motion).
model CartPendulum "inverted pendulum on a cart with viscous friction"
  constant Real g = 9.81 "gravity";
  parameter Real M(unit = "kg") = 1.0 "cart mass";
  parameter Real mp(unit = "kg") = 0.2 "pendulum mass";
  parameter Real l(unit = "m") = 0.5 "pendulum length";
  parameter Real b(unit = "N.s/m") = 0.1 "cart friction";
  parameter Real ml = mp * l "mass times length";
  input Real F(unit = "N") "force on the cart";
  Real p(start = 0.0, unit = "m") "cart position";
  Real v(start = 0.0, unit = "m/s") "cart velocity";
  Real th(start = 0.1, unit = "rad") "pendulum angle from upright";
  Real w(start = 0.0, unit = "rad/s") "angular velocity";
equation
  der(p) = v;
  der(th) = w;
  (M + mp) * der(v) + ml * cos(th) * der(w) = F - b * v + ml * sin(th) * w ^ 2;
  ml * cos(th) * der(v) + ml * l * der(w) = ml * g * sin(th);
end CartPendulum;
