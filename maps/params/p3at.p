; ARIA robot parameters for the p3at, the lines beliefbot reads (from ARIA's params/p3at.p
; as listed in the workplace's reference/robots.md). Units: mm, degrees. AngleConvFactor is
; written as in ARIA's files, 0.001534 (2 pi / 4096); the reference's table rounds it to 0.00153.

[General settings]
Class            Pioneer
Subclass         p3at
RobotRadius      500.00000
RobotWidth       505.00000
RobotLength      626.00000
RobotLengthFront 313.00000
RobotLengthRear  313.00000
MaxRVelocity     300
MaxVelocity      1200
SwitchToBaudRate 38400
AngleConvFactor  0.001534   ; radians per angular unit (2PI/4096)
DistConvFactor   0.46500
VelConvFactor    1.00000
RangeConvFactor  1.00000
DiffConvFactor   0.00340
SonarNum         16

[Sonar]
; SonarUnit index x y heading
SonarUnit 0 147 136 90
SonarUnit 1 193 119 50
SonarUnit 2 227 79 30
SonarUnit 3 245 27 10
SonarUnit 4 245 -27 -10
SonarUnit 5 227 -79 -30
SonarUnit 6 193 -119 -50
SonarUnit 7 147 -136 -90
SonarUnit 8 -144 -136 -90
SonarUnit 9 -189 -119 -130
SonarUnit 10 -223 -79 -150
SonarUnit 11 -241 -27 -170
SonarUnit 12 -241 27 170
SonarUnit 13 -223 79 150
SonarUnit 14 -189 119 130
SonarUnit 15 -144 136 90
