// Written by hand (not by gpsafe): a cart on a spring and a damper, pushed by a force.
model MassSpringDamper "mass-spring-damper pushed by a force"
  parameter Real m(unit = "kg") = 1.5 "mass of the cart";
  parameter Real k(unit = "N/m") = 2.0 "spring stiffness";
  parameter Real c(unit = "N.s/m") = 0.4 "viscous damping";
  parameter Real x_wall(unit = "m") = 1.0 "position of the wall";
  input Real F(unit = "N", min = -3.0, max = 3.0) "force on the cart";
  Real pos(start = 0.0, unit = "m") "position";
  Real vel(start = 0.0, unit = "m/s") "velocity";
  output Real gap(unit = "m") "distance to the wall";
equation
  der(pos) = vel;
  m * der(vel) = -k * pos - c * vel + F;
  gap = x_wall - pos;
end MassSpringDamper;
