// Issue #14, item 3: a 20 µm sphere joined to an 80 x 80 x 40 µm plate by a neck of radius
// a = 5 µm (the sphere's centre d = sqrt(R² − a²) above the plate top), as ONE conforming
// volume (OpenCASCADE boolean union), in µm. jobs/bench-contact.sh sets h with -setnumber.
SetFactory("OpenCASCADE");
If (!Exists(h))
  h = 8;
EndIf
R = 20; a = 5; d = Sqrt(R*R - a*a);
Box(1) = {0, 0, 0, 80, 80, 40};
Sphere(2) = {40, 40, 40 + d, R};
BooleanUnion{ Volume{1}; Delete; }{ Volume{2}; Delete; }
Mesh.CharacteristicLengthMax = h;
Mesh.CharacteristicLengthMin = h/4;
Mesh.MshFileVersion = 4.1;
